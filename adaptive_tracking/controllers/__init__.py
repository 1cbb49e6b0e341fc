"""The paper's controller (ABTTC) and its baseline (AJAC), written against `ControlModel` only;
`OnlineController` runs either in a user's own loop; `registry` names them for the commands.
Beside them what only controllers use: their gains (`gains`) and the rules that derive default
gains for any arm (`default_gains`), the box projection (`projection`), the task (`task`), and
the right inverses of J_hat with their rates (`inverse`). A new controller goes here, with an
entry in `registry`."""

from adaptive_tracking.controllers import registry
from adaptive_tracking.controllers.abttc import ABTTC
from adaptive_tracking.controllers.ajac import AJAC
from adaptive_tracking.controllers.base import (
    Controller,
    JointLimitTerm,
    Measurement,
    NullSpacePosture,
    Reference,
)
from adaptive_tracking.controllers.online import OnlineController

__all__ = ["ABTTC", "AJAC", "Controller", "JointLimitTerm", "Measurement", "NullSpacePosture",
           "OnlineController",
           "Reference", "registry"]
