"""adaptive_tracking: adaptive task-space trajectory tracking for robot arms whose kinematics
and dynamics are only partly known.

Layers (each knows only the one below it):
    robots          URDF + task frame + task axes + gravity -> Pinocchio model (registry of named robots)
    dynamics        Slotine-Li dynamic regressor Y_d reduced to base parameters
    kinematics      kinematic regressor Y_k, estimated Jacobian J_hat and its rate
    space_robot     the paper's 2-link free-floating space robot (analytic oracle, floating model)
    controllers     ABTTC (the paper) and AJAC (the baseline), written against `ControlModel`
    simulation      true plant, RK4 / sampled-data closed loop, logs and metrics
    experiments     the paper's section 4 and generic scenarios on any arm
    viz, server     meshcat replays and the HTTP index of runs
"""

__version__ = "0.1.0"
