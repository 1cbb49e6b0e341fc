"""A disk cache of each model's base-parameter selection: the (base, dependent, E) that the
pivoted QR of a stacked regressor gives `DynamicRegressor` and `KinematicRegressor`, so that a
process which builds the same control model again (every `run`, every study worker) skips the
300-state sampling and the QR.

Key: sha256 of everything the stacked regressor depends on, read from the Pinocchio model
itself, so the URDF's content, the frame, the task axes, locked joints and a repaired inertia all
enter through what they change: the joint tree (names, types, parents, indices), every joint
placement, inertia, armature and limit (the random states are drawn within the limits), gravity,
the frame's placement and parent; plus the caller's own settings (kind, samples, seed, joint
terms, task rows, mode) and the versions of this format, pinocchio and numpy. Two models with the
same key give bit-identical stacked regressors, hence the same QR.

Entries live as ROOT/KEY.npz in `io.disk_cache.cache_root("structure")` ($ADAPTIVE_TRACKING_CACHE_DIR/
structure, else ~/.cache/adaptive_tracking/structure), are written atomically and are safe to
delete. An entry is checked on load (names, dtypes, shapes, indices a partition of the columns,
E finite); anything else is rebuilt and rewritten. ADAPTIVE_TRACKING_STRUCTURE_CACHE=off turns the
cache off (every build samples and factors again).
"""

from __future__ import annotations

import hashlib
import os
from typing import Callable

import numpy as np

from adaptive_tracking.io.disk_cache import ArrayStore

FORMAT_VERSION = 1
SWITCH_ENVIRONMENT = "ADAPTIVE_TRACKING_STRUCTURE_CACHE"
STORE = ArrayStore("structure")


def enabled() -> bool:
    return os.environ.get(SWITCH_ENVIRONMENT, "on").strip().lower() not in ("off", "0", "no")


def model_digest(model, *settings, dynamics: bool = True) -> str:
    """The cache key of `model` with the caller's `settings` (module docstring).
    `dynamics=False`: the kinematics only (joint tree, placements, position limits, gravity's
    direction, frames), for results that no inertia, armature or friction can change (the
    placement of a path, `scenario.placement_cache`)."""
    import pinocchio as pin

    digest = hashlib.sha256()
    digest.update(repr((FORMAT_VERSION, pin.__version__, np.__version__, dynamics,
                        settings)).encode())
    for k in range(model.njoints):
        joint = model.joints[k]
        digest.update(repr((model.names[k], joint.shortname(), int(model.parents[k]),
                            int(joint.idx_q), int(joint.nq), int(joint.idx_v),
                            int(joint.nv))).encode())
        digest.update(np.asarray(model.jointPlacements[k].homogeneous, dtype=float).tobytes())
        if dynamics:
            digest.update(np.asarray(model.inertias[k].toDynamicParameters(),
                                     dtype=float).tobytes())
    limits = ("lowerPositionLimit", "upperPositionLimit")
    if dynamics:
        limits += ("armature", "velocityLimit", "effortLimit", "rotorInertia", "rotorGearRatio",
                   "damping", "friction")
    for name in limits:
        digest.update(np.asarray(getattr(model, name), dtype=float).tobytes())
    digest.update(np.asarray(model.gravity.vector, dtype=float).tobytes())
    for frame in model.frames:
        digest.update(repr((frame.name, int(frame.parentJoint), str(frame.type))).encode())
        digest.update(np.asarray(frame.placement.homogeneous, dtype=float).tobytes())
    return digest.hexdigest()[:32]


def _valid(entry: dict | None, columns: int) -> bool:
    """Whether a loaded entry is a well-formed selection over `columns` full columns."""
    if entry is None or set(entry) != {"base", "dependent", "E"}:
        return False
    base, dependent, regrouping = entry["base"], entry["dependent"], entry["E"]
    if base.ndim != 1 or dependent.ndim != 1 or regrouping.ndim != 2:
        return False
    if base.dtype.kind != "i" or dependent.dtype.kind != "i" or regrouping.dtype != np.float64:
        return False
    if regrouping.shape != (base.size, columns if base.size else regrouping.shape[1]):
        return False
    together = np.concatenate([base, dependent])
    return (together.size == columns and np.array_equal(np.sort(together), np.arange(columns))
            and bool(np.all(np.isfinite(regrouping))))


def cached_base_columns(key: str, columns: int,
                        build: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]]):
    """(base, dependent, E) of the stacked regressor that `build()` factors (it samples and
    runs the pivoted QR), from the cache under `key` when a valid entry is there, else built
    and stored. `columns`: the full parameter count (the entry's shape check)."""
    if not enabled():
        return build()
    entry = STORE.load(key)
    if _valid(entry, columns):
        return entry["base"], entry["dependent"], entry["E"]
    base, dependent, regrouping = build()
    STORE.store(key, {"base": np.asarray(base), "dependent": np.asarray(dependent),
                      "E": np.asarray(regrouping)})
    return base, dependent, regrouping
