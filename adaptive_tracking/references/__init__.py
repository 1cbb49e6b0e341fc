"""What the task frame should do: desired trajectories (position and orientation) and the
external disturbances of an experiment.

    trajectories   Circle, FigureEight, MinimumJerk, Blend, ... (x_d, x_d', x_d'' in metres, seconds)
    orientation    desired orientations for pose tasks (rotation-vector error conventions)
    disturbances   joint-torque disturbances tau_d(t) (the paper's, constant, sinusoidal)

A new trajectory or disturbance goes here; each produces `controllers.base.Reference` samples.
"""
