"""The robot model layer: a URDF with its task frame, axes and gravity becomes a Pinocchio model,
and from it what a controller may know.

    robots             the registry of named robots and `load` (URDF + task frame + axes + gravity)
    urdf_checks        checks of a URDF's inertias and limits before it is used
    urdf_edit          edited URDFs: payloads, tools, perturbed "true" robots (lxml)
    joint_coordinates  continuous joints' (cos, sin) coordinates and the tangent space
    dynamics           the Slotine-Li dynamic regressor Y_d reduced to base parameters, joint terms
    kinematics         the kinematic regressor Y_k, the estimated Jacobian J_hat and its rate
    control_model      the seam: what a controller needs from a robot (`ControlModel`)
    pinocchio_model    `PinocchioControlModel`, the URDF-generic implementation of that seam
    payload            a payload at the task frame as link parameters

A new robot-model feature (a joint type, a task type, a parameterization) goes here. Nothing in
this layer knows controllers, plants or scenarios.
"""
