"""Placements of repeated scenarios from a cache: `cached_placement(kinematics, robot_name,
**place_arguments)` returns what `placement.place_trajectory` would (it calls it on a miss), so
that running the same scenario again (a second `run`, the ABTTC and AJAC cases of one study
draw, study draws whose factors leave the true arm's kinematics alone: payload, friction,
parameter error) skips the rest-posture search and the inverse kinematics along the path
(0.1-0.5 s a case, most of a study case's set-up).

Key: the TRUE arm's kinematics (`model.structure_cache.model_digest(..., dynamics=False)`:
joint tree, placements, position limits, gravity, frames: the tool offset and the length
perturbation enter here, the payload and inertias do not, since no inverse kinematics reads
them), the task rows and every argument of `place_trajectory`; without the seed when the
placement is the ready pose or a given rest posture (the seed draws only the postures searched
after those, so it cannot change such a result: one entry serves every draw of a study). Kept
per process and on disk
(`io.disk_cache.cache_root("placement")`, atomic .npz, safe to delete); an entry whose arrays do
not fit the arm is rebuilt. Only successful placements are kept (a refusal is computed again
and says the same). Not cached: paths read from a waypoint file (their content would have to
be part of the key) and every build with ADAPTIVE_TRACKING_STRUCTURE_CACHE=off.

A hit rebuilds the trajectory objects from their arguments (`make_trajectory`, `Blend`), which
are cheap and deterministic, and marks `search["cached"] = True`; its `seconds` stay those of
the search that found it.
"""

from __future__ import annotations

import json

import numpy as np

from adaptive_tracking.io.disk_cache import ArrayStore
from adaptive_tracking.model import structure_cache
from adaptive_tracking.scenario.placement import (
    PathCheck,
    Placement,
    make_trajectory,
    place_trajectory,
)

FORMAT_VERSION = 1
STORE = ArrayStore("placement")
_MEMORY: dict[str, dict] = {}
_MEMORY_LIMIT = 256
# rest postures that `place_trajectory` tries before (or instead of) any seeded sample
SEED_FREE = ("ready pose", "given rest posture")
_ARRAYS = ("q_rest", "q0", "dq0", "x0", "center", "t", "q", "scalars")


def _canonical(value):
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return repr(value)
    return [_canonical(v) for v in np.asarray(value, dtype=float).ravel().tolist()] + [
        list(np.shape(value))]


def placement_key(kinematics, robot_name: str, arguments: dict) -> str:
    """The cache key of one placement (module docstring)."""
    settings = (FORMAT_VERSION, "placement", robot_name, kinematics.frame_id,
                kinematics.rows.tolist(), list(np.asarray(kinematics.plant.task_rows).tolist()),
                sorted((name, _canonical(value)) for name, value in arguments.items()))
    return structure_cache.model_digest(kinematics.model, repr(settings), dynamics=False)


def _entry(placement: Placement) -> dict:
    """The arrays of a placement, copied (the caller may change its placement's arrays)."""
    path = placement.path
    copy = np.array
    return {
        "q_rest": copy(placement.q_rest), "q0": copy(placement.q0), "dq0": copy(placement.dq0),
        "x0": copy(placement.x0), "center": copy(placement.center), "t": copy(path.t),
        "q": copy(path.q),
        "scalars": np.array([path.min_singular_value, path.min_singular_time,
                             path.singular_threshold]),
        "search": np.array(json.dumps(placement.search)),
    }


def _fits(entry: dict | None, kinematics) -> bool:
    """Whether a stored entry is a placement of this arm (names, shapes, finite values)."""
    if entry is None or set(entry) != set(_ARRAYS) | {"search"}:
        return False
    nq, n, m = kinematics.model.nq, kinematics.lower.size, kinematics.rows.size
    shapes = {"q_rest": (nq,), "q0": (nq,), "dq0": (n,), "x0": (m,), "center": (m,),
              "scalars": (3,)}
    if any(entry[name].shape != shape for name, shape in shapes.items()):
        return False
    t, q = entry["t"], entry["q"]
    if t.ndim != 1 or q.shape != (t.size, nq) or entry["search"].shape != ():
        return False
    return all(entry[name].dtype == np.float64 and np.all(np.isfinite(entry[name]))
               for name in _ARRAYS)


def _placement(entry: dict, kinematics, arguments: dict) -> Placement:
    """The Placement of a stored entry, its trajectories rebuilt as `place_trajectory` builds
    them (centred on the stored centre)."""
    from adaptive_tracking.references import trajectories

    axes = "".join("xyz"[r] for r in kinematics.rows)
    center = np.array(entry["center"])
    base = make_trajectory(arguments["kind"], center, arguments["size"], axes,
                           arguments["period"], arguments["duration"], arguments["plane"])
    blend_time = arguments["blend_time"]
    x0 = np.array(entry["x0"])
    reference = trajectories.Blend(base, x0, blend_time) if blend_time > 0 else base
    smallest, smallest_at, threshold = (float(v) for v in entry["scalars"])
    path = PathCheck(np.array(entry["t"]), np.array(entry["q"]), smallest, smallest_at,
                     threshold)
    search = {**json.loads(str(entry["search"])), "cached": True}
    return Placement(q_rest=np.array(entry["q_rest"]), q0=np.array(entry["q0"]),
                     dq0=np.array(entry["dq0"]), x0=x0, center=center, base_trajectory=base,
                     reference=reference, path=path, search=search)


def cached_placement(kinematics, robot_name: str, **arguments) -> Placement:
    """`place_trajectory(kinematics, robot_name, **arguments)`, from the cache when it can
    (module docstring)."""
    if arguments.get("trajectory") is not None or not structure_cache.enabled():
        return place_trajectory(kinematics, robot_name, **arguments)
    arguments = {name: value for name, value in arguments.items() if name != "trajectory"}
    unseeded = {name: value for name, value in arguments.items() if name != "seed"}
    keys = (placement_key(kinematics, robot_name, unseeded),
            placement_key(kinematics, robot_name, arguments))
    for key in keys:
        entry = _MEMORY.get(key)
        if entry is None:
            entry = STORE.load(key)
        if _fits(entry, kinematics):
            _MEMORY[key] = entry
            return _placement(entry, kinematics, arguments)
    placement = place_trajectory(kinematics, robot_name, **arguments)
    entry = _entry(placement)
    # The seed only draws the searched postures, tried after the ready pose or instead of a
    # given one: a placement found without them holds for every seed.
    key = keys[0] if placement.search.get("rest_posture") in SEED_FREE else keys[1]
    if len(_MEMORY) >= _MEMORY_LIMIT:
        _MEMORY.pop(next(iter(_MEMORY)))
    _MEMORY[key] = entry
    STORE.store(key, entry)
    return placement
