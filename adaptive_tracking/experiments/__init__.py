"""Experiments built on the controllers and the simulator (the paper's section 4 in `paper`)."""
