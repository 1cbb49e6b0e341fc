"""The paper's controller (ABTTC) and its baseline (AJAC), written against `ControlModel` only."""

from adaptive_tracking.controllers.abttc import ABTTC
from adaptive_tracking.controllers.ajac import AJAC
from adaptive_tracking.controllers.base import (
    Controller,
    Measurement,
    NullSpacePosture,
    Reference,
)

__all__ = ["ABTTC", "AJAC", "Controller", "Measurement", "NullSpacePosture", "Reference"]
