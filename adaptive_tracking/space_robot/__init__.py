"""The paper's 2-link free-floating space robot (section 4): Table 1 and the parameters it
implies (eq. 56), an analytic ControlModel in the paper's parameterization (the independent
oracle), the physical floating-base Pinocchio model for cross-checks and replays, and least
squares maps of parameters between models.

The URDF `urdf/space_robot_2link.urdf` is its dynamically equivalent fixed-base planar 3R arm
(registered as `space_robot_2link`); `urdf/space_robot_2link_floating.urdf` is the physical robot.
"""

from adaptive_tracking.space_robot.analytic import SpaceRobotAnalyticModel
from adaptive_tracking.space_robot.fitting import (
    FittedInitialEstimates,
    fit_dynamic_parameters,
    fit_kinematic_parameters,
    fit_paper_initial_estimates,
)
from adaptive_tracking.space_robot.floating import (
    base_position,
    floating_configuration,
    floating_robot_models,
    floating_urdf_path,
)
from adaptive_tracking.space_robot.parameters import (
    PAPER_EXPERIMENT,
    TABLE1,
    EquivalentArm,
    PaperExperiment,
    SpaceRobotTable,
    equivalent_arm_parameters,
    paper_dynamic_parameters,
    paper_kinematic_parameters,
)

__all__ = [
    "PAPER_EXPERIMENT",
    "TABLE1",
    "EquivalentArm",
    "FittedInitialEstimates",
    "PaperExperiment",
    "SpaceRobotAnalyticModel",
    "SpaceRobotTable",
    "base_position",
    "equivalent_arm_parameters",
    "fit_dynamic_parameters",
    "fit_kinematic_parameters",
    "fit_paper_initial_estimates",
    "floating_configuration",
    "floating_robot_models",
    "floating_urdf_path",
    "paper_dynamic_parameters",
    "paper_kinematic_parameters",
]
