"""The named choices the command line offers, in a module that imports nothing, so building the
parser (`adaptive-tracking --help`) needs no numpy.

The scenario modules take their kinds from here (one source); the controller names are the
controller registry's, spelled again here because the registry imports the controllers (a test
checks the two agree).
"""

CONTROLLER_NAMES = ("abttc", "ajac")
TRAJECTORY_KINDS = ("circle", "figure8", "ptp", "waypoints")
DISTURBANCE_KINDS = ("none", "paper", "constant", "sine")
BACKEND_NAMES = ("python", "compiled", "auto")  # simulation.simulator.BACKENDS
# What `run`, `bench` and a study set on top of ScenarioConfig's defaults for arms (issue 10's
# defaults; `ScenarioConfig.for_arm`): the URDF's <dynamics> friction and damping in the truth,
# the model's per-joint armature, viscous and Coulomb columns, drift protection on both laws.
# (The kinematic prediction error, `--kinematic-prediction`, is not among them: it costs 10-16 %
# of RMS on these runs; docs/guide/learning.md.)
ARM_DEFAULTS = {"truth_friction": "urdf", "model_friction": True, "projection": True}
# rad/s: the width of the controllers' smooth Coulomb sign tanh(q_r' / width) (model.dynamics,
# JointTerms, explains why it is narrower than identification's 0.05)
CONTROL_COULOMB_WIDTH = 0.01
