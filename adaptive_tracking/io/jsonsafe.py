"""`json_safe`: a value as JSON can hold it (numpy scalars and arrays as Python values, NaN and
inf as None, paths as strings), in a module that imports only numpy, so a process that only
writes reports (bench's parent, the server) does not import the controllers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def json_safe(value):
    """Numbers, strings, lists and dicts only (numpy scalars/arrays converted, NaN/inf -> None)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if np.isfinite(number) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value
