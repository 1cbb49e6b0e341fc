"""The paper's controller (ABTTC) and its baseline (AJAC), written against `ControlModel` only;
`OnlineController` runs either in a user's own loop; `registry` names them for the commands."""

from adaptive_tracking.controllers import registry
from adaptive_tracking.controllers.abttc import ABTTC
from adaptive_tracking.controllers.ajac import AJAC
from adaptive_tracking.controllers.base import (
    Controller,
    Measurement,
    NullSpacePosture,
    Reference,
)
from adaptive_tracking.controllers.online import OnlineController

__all__ = ["ABTTC", "AJAC", "Controller", "Measurement", "NullSpacePosture", "OnlineController",
           "Reference", "registry"]
