"""A URDF's visual geometry model without loading its meshes again: what
`pinocchio.buildGeomFromUrdf` gives (each geometry object's name, joint, frame, placement,
shape, mesh file, scale and colour) kept on disk, keyed by the URDF's content.

Why: buildGeomFromUrdf reads every visual mesh through assimp and builds its collision tree
(~0.5-0.7 s for panda), although a replay only needs each object's placement and its mesh's
triangles, which `viz.meshes.mesh_buffers` already keeps on disk per mesh file. A stored entry
rebuilds the geometry model with the shapes as they were (boxes, spheres, cylinders, capsules,
cones) and each mesh as an empty placeholder that keeps its file and scale; `mesh_buffers`
loads a placeholder's triangles from the file when its own cache has no entry for them.

Key (`geometry_key`): this format, Pinocchio's version, the URDF's bytes (not its place: `run`
writes the same true_robot.urdf into a new directory every time) and, where its mesh names
need them, the folders package:// names resolve against and the working folder (against which
Pinocchio resolves a relative name). An entry is used only when it
is whole and consistent (every array present with matching lengths, joints and frames inside
the model, every mesh file still there); anything else is rebuilt from the URDF and stored
again, never trusted. Entries live in `io.disk_cache.cache_root("visuals")` and are safe to delete.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import numpy as np

VISUAL_FORMAT_VERSION = 1
_SHAPES = ("mesh", "box", "sphere", "cylinder", "capsule", "cone")
_FIELDS = {"names", "shapes", "sizes", "parent_joints", "parent_frames", "placements",
           "mesh_paths", "mesh_scales", "colors"}


def geometry_key(urdf: Path, package_dirs) -> str | None:
    """The cache key of `urdf`'s visual geometry (module docstring); None when the file cannot
    be read."""
    import pinocchio as pin

    try:
        content = Path(urdf).read_bytes()
    except OSError:
        return None
    # Where the mesh files resolve matters only for the kinds of names the URDF uses: the
    # package folders (and ROS_PACKAGE_PATH) for package:// names, the working folder for
    # relative ones; absolute names (what `run`'s true_robot.urdf has) need neither, so the
    # same file written into a new run directory every time is one entry.
    names = re.findall(rb"""filename\s*=\s*["']([^"']*)["']""", content)
    context: list = []
    if any(name.startswith(b"package://") for name in names):
        context += [tuple(str(Path(p).resolve()) for p in package_dirs),
                    os.environ.get("ROS_PACKAGE_PATH")]
    if any(not name.startswith((b"package://", b"file://", b"/")) for name in names):
        context.append(os.getcwd())
    settings = repr((VISUAL_FORMAT_VERSION, pin.__version__, hashlib.sha256(content).hexdigest(),
                     context))
    return hashlib.sha256(settings.encode()).hexdigest()[:32]


def _shape_of(geometry) -> tuple[str, tuple[float, float, float]] | None:
    """(shape name, sizes) of a coal geometry, None for one this cache does not describe."""
    kind = type(geometry).__name__
    if kind == "Box":
        return "box", tuple(float(v) for v in geometry.halfSide)
    if kind == "Sphere":
        return "sphere", (float(geometry.radius), 0.0, 0.0)
    if kind in ("Cylinder", "Capsule", "Cone"):
        return kind.lower(), (float(geometry.radius), float(geometry.halfLength), 0.0)
    if kind.startswith("BVHModel"):
        return "mesh", (0.0, 0.0, 0.0)
    return None


def _geometry_of(shape: str, sizes: np.ndarray):
    import coal

    if shape == "box":
        return coal.Box(*(2.0 * sizes))
    if shape == "sphere":
        return coal.Sphere(float(sizes[0]))
    if shape == "cylinder":
        return coal.Cylinder(float(sizes[0]), 2.0 * float(sizes[1]))
    if shape == "capsule":
        return coal.Capsule(float(sizes[0]), 2.0 * float(sizes[1]))
    if shape == "cone":
        return coal.Cone(float(sizes[0]), 2.0 * float(sizes[1]))
    return coal.BVHModelOBBRSS()  # a mesh: an empty placeholder, filled from its file on use


def describe(visual) -> dict[str, np.ndarray] | None:
    """The arrays stored for a visual GeometryModel, or None when one of its objects has a
    shape this cache does not describe (then nothing is stored)."""
    rows = []
    for k in range(len(visual.geometryObjects)):
        item = visual.geometryObjects[k]
        shape = _shape_of(item.geometry)
        if shape is None or (shape[0] == "mesh" and not item.meshPath):
            return None
        rows.append((item, *shape))
    return {
        "names": np.array([item.name for item, _, _ in rows], dtype=str),
        "shapes": np.array([shape for _, shape, _ in rows], dtype=str),
        "sizes": np.array([sizes for _, _, sizes in rows], dtype=float).reshape(-1, 3),
        "parent_joints": np.array([int(item.parentJoint) for item, _, _ in rows], dtype=np.int64),
        "parent_frames": np.array([int(item.parentFrame) for item, _, _ in rows], dtype=np.int64),
        "placements": np.array([item.placement.homogeneous for item, _, _ in rows],
                               dtype=float).reshape(-1, 4, 4),
        "mesh_paths": np.array([item.meshPath for item, _, _ in rows], dtype=str),
        "mesh_scales": np.array([item.meshScale for item, _, _ in rows], dtype=float).reshape(-1, 3),
        "colors": np.array([item.meshColor for item, _, _ in rows], dtype=float).reshape(-1, 4),
    }


def rebuild(model, entry: dict[str, np.ndarray]):
    """The GeometryModel of a stored entry for `model`, or None when the entry is damaged or
    does not fit the model (module docstring)."""
    import pinocchio as pin

    if set(entry) != _FIELDS:
        return None
    count = len(entry["names"])
    shapes = {"sizes": (3,), "placements": (4, 4), "mesh_scales": (3,), "colors": (4,)}
    if any(len(entry[name]) != count for name in _FIELDS) or any(
            entry[name].shape[1:] != shape for name, shape in shapes.items()):
        return None
    if not all(np.all(np.isfinite(entry[name])) for name in shapes):
        return None
    joints, frames = entry["parent_joints"], entry["parent_frames"]
    if count and (joints.min() < 0 or joints.max() >= model.njoints or frames.min() < 0
                  or frames.max() >= model.nframes):
        return None
    if any(shape not in _SHAPES for shape in entry["shapes"]):
        return None
    if any(shape == "mesh" and not os.path.isfile(path)
           for shape, path in zip(entry["shapes"], entry["mesh_paths"])):
        return None  # a mesh file went away: the URDF is read again (and says so)
    visual = pin.GeometryModel()
    for k in range(count):
        placement = entry["placements"][k]
        item = pin.GeometryObject(
            str(entry["names"][k]), int(joints[k]),
            pin.SE3(placement[:3, :3].copy(), placement[:3, 3].copy()),
            _geometry_of(str(entry["shapes"][k]), entry["sizes"][k]),
            str(entry["mesh_paths"][k]), entry["mesh_scales"][k].copy(), False,
            entry["colors"][k].copy())
        item.parentFrame = int(frames[k])
        visual.addGeometryObject(item)
    return visual


def visual_geometry(model, urdf: Path, package_dirs):
    """`pin.buildGeomFromUrdf(model, urdf, VISUAL, package_dirs)`, from the disk cache when this
    URDF was read before (module docstring); raises what buildGeomFromUrdf raises."""
    import pinocchio as pin

    from adaptive_tracking.io.disk_cache import ArrayStore

    store = ArrayStore("visuals")
    key = geometry_key(urdf, package_dirs)
    entry = None if key is None else store.load(key)
    if entry is not None:
        visual = rebuild(model, entry)
        if visual is not None:
            return visual
    visual = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL,
                                   package_dirs=[str(p) for p in package_dirs])
    arrays = describe(visual) if key is not None else None
    if arrays is not None:
        store.store(key, arrays)
    return visual
