"""The payload model every part shares: a solid sphere held rigidly at the tool tip.

The true plant gets it merged into the inertia of the joint that holds the tool; the default-gain
rule uses the same body to size the prior uncertainty of the dynamic parameters.

Units: kg, m, kg m^2.
"""

from __future__ import annotations

import numpy as np

# A solid sphere of this radius models the payload (inertia 2/5 m r^2 about its centre).
PAYLOAD_RADIUS = 0.04  # m


def payload_inertia(mass: float, radius: float = PAYLOAD_RADIUS):
    """Spatial inertia (pin.Inertia) of a solid sphere (kg, m) about its own centre."""
    import pinocchio as pin

    return pin.Inertia(mass, np.zeros(3), np.eye(3) * 0.4 * mass * radius**2)
