"""Visual meshes as compact meshcat geometry: Pinocchio's loaded visual geometry (coal BVH,
already scaled) turned into float32/uint32 buffers, optionally simplified by vertex clustering
(`resolution`, metres) and quantized to int16, which keeps replays light. Used by the scene
helpers of replays and the live view.
"""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------- geometry types


def _geometry_classes():
    import meshcat.geometry as mg

    class TextTexture(mg.Texture):
        """meshcat's `_text` texture (drawn on a canvas by the viewer; black text)."""

        def __init__(self, text: str, font_size: int = 72, font_face: str = "sans-serif"):
            super().__init__()
            self.text, self.font_size, self.font_face = text, font_size, font_face

        def lower(self, object_data):
            return {"uuid": self.uuid, "type": "_text", "text": self.text,
                    "font_size": self.font_size, "font_face": self.font_face}

    class Plane(mg.Geometry):
        """three.js PlaneGeometry in the local xy plane, normal +z. Sizes in m."""

        def __init__(self, width: float, height: float):
            super().__init__()
            self.width, self.height = width, height

        def lower(self, object_data):
            return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width,
                    "height": self.height, "widthSegments": 1, "heightSegments": 1}

    return TextTexture, Plane


def color_int(rgba) -> int:
    rgb = np.clip(np.asarray(rgba, dtype=float)[:3], 0.0, 1.0)
    r, g, b = (int(round(255 * c)) for c in rgb)
    return (r << 16) | (g << 8) | b


def simplify_mesh(vertices: np.ndarray, faces: np.ndarray, resolution: float | None):
    """Vertex clustering: snap vertices to a grid of `resolution` m, merge each cell's vertices
    into their mean and drop triangles that collapse. Returns (vertices (V,3) float32,
    faces (F,3) uint32). `resolution=None` keeps the mesh as is."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if resolution and len(vertices):
        cells = np.floor(vertices / resolution).astype(np.int64)
        _, cluster, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.ravel()
        merged = np.zeros((counts.size, 3))
        np.add.at(merged, cluster, vertices)
        merged /= counts[:, None]
        remapped = cluster[faces]
        keep = ((remapped[:, 0] != remapped[:, 1]) & (remapped[:, 1] != remapped[:, 2])
                & (remapped[:, 0] != remapped[:, 2]))
        remapped = remapped[keep]
        # Two triangles on the same three vertices (either winding) are one too many.
        _, first = np.unique(np.sort(remapped, axis=1), axis=0, return_index=True)
        faces = remapped[np.sort(first)]
        vertices = merged
    return vertices.astype(np.float32), faces.astype(np.uint32)


_MESH_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
MESH_FORMAT_VERSION = 1


def _disk_key(mesh_path: str, scale: tuple, resolution: float | None) -> str | None:
    """The disk-cache key of a mesh's buffers: the file's content (sha256), the scale, the
    resolution, this format and pinocchio's version (its coal loads the file); None when the
    file cannot be read."""
    import hashlib

    import pinocchio as pin

    try:
        with open(mesh_path, "rb") as stream:
            content = hashlib.sha256(stream.read()).hexdigest()
    except OSError:
        return None
    settings = repr((MESH_FORMAT_VERSION, pin.__version__, content, scale, resolution))
    return hashlib.sha256(settings.encode()).hexdigest()[:32]


def _stored_buffers(key: str | None):
    """(vertices, faces) of a valid disk entry, else None (a damaged entry is rebuilt)."""
    from adaptive_tracking.io.disk_cache import ArrayStore

    entry = None if key is None else ArrayStore("meshes").load(key)
    if entry is None or set(entry) != {"vertices", "faces"}:
        return None
    vertices, faces = entry["vertices"], entry["faces"]
    if (vertices.dtype != np.float32 or faces.dtype != np.uint32 or vertices.ndim != 2
            or faces.ndim != 2 or vertices.shape[1:] != (3,) or faces.shape[1:] != (3,)
            or not np.all(np.isfinite(vertices))
            or (faces.size and int(faces.max()) >= len(vertices))):
        return None
    return vertices, faces


def mesh_buffers(geometry_object, resolution: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V,3) and faces (F,3) of a mesh geometry object (coal BVH, already scaled),
    cached per mesh file, scale and resolution: in this process (panda draws finger.dae twice;
    bench and paper write many replays of the same robot in one process) and on disk
    (`io.disk_cache.cache_root("meshes")`, keyed by the file's content: reading the triangles
    out of coal and simplifying them costs a replay ~0.5 s of panda)."""
    key = disk_key = None
    if geometry_object.meshPath:
        scale = tuple(np.round(geometry_object.meshScale, 9))
        key = (geometry_object.meshPath, scale, resolution)
        if key in _MESH_CACHE:
            return _MESH_CACHE[key]
        disk_key = _disk_key(geometry_object.meshPath, scale, resolution)
        stored = _stored_buffers(disk_key)
        if stored is not None:
            _MESH_CACHE[key] = stored
            return stored
    geometry = geometry_object.geometry
    if geometry.num_tris == 0 and geometry_object.meshPath:
        # a placeholder of `viz.visual_cache` (the geometry model came from its disk cache)
        import coal

        geometry = coal.MeshLoader().load(geometry_object.meshPath,
                                          np.asarray(geometry_object.meshScale, dtype=float))
    faces = np.array([[tri[0], tri[1], tri[2]] for tri in
                      (geometry.tri_indices(k) for k in range(geometry.num_tris))],
                     dtype=np.int64).reshape(-1, 3)
    buffers = simplify_mesh(np.asarray(geometry.vertices()), faces, resolution)
    if key is not None:
        _MESH_CACHE[key] = buffers
    if disk_key is not None:
        from adaptive_tracking.io.disk_cache import ArrayStore

        ArrayStore("meshes").store(disk_key, {"vertices": buffers[0], "faces": buffers[1]})
    return buffers


def meshcat_geometry(geometry_object, resolution: float | None):
    """(meshcat geometry, intrinsic 4x4 placement) for a Pinocchio visual geometry object, or
    None when the shape has no meshcat counterpart."""
    import meshcat.geometry as mg

    geometry = geometry_object.geometry
    kind = type(geometry).__name__
    intrinsic = np.eye(4)
    if kind == "Box":
        return mg.Box(list(2.0 * np.asarray(geometry.halfSide))), intrinsic
    if kind == "Sphere":
        return mg.Sphere(float(geometry.radius)), intrinsic
    if kind in ("Cylinder", "Capsule", "Cone"):
        # meshcat's cylinder axis is local y, URDF/coal's is z: rotate by +90 deg about x.
        intrinsic[:3, :3] = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
        height = 2.0 * float(geometry.halfLength)
        radius = float(geometry.radius)
        if kind == "Capsule":
            height += 2.0 * radius
        if kind == "Cone":
            return mg.Cylinder(height, radiusTop=0.0, radiusBottom=radius), intrinsic
        return mg.Cylinder(height, radius=radius), intrinsic
    if hasattr(geometry, "tri_indices") and hasattr(geometry, "num_tris"):
        vertices, faces = mesh_buffers(geometry_object, resolution)
        if len(faces) == 0:
            return None
        quantized = quantized_mesh(vertices, faces, resolution)
        if quantized is None:
            return mg.TriangularMeshGeometry(vertices, faces), intrinsic
        mesh, quantum = quantized
        intrinsic[:3, :3] *= quantum  # int16 coordinates -> metres, on the static child node
        return mesh, intrinsic
    return None


def quantized_mesh(vertices: np.ndarray, faces: np.ndarray, resolution: float | None):
    """(meshcat geometry with int16 positions and uint16 indices, quantum in m), or None when
    the mesh does not fit (over 65535 vertices, or too large for int16 at a tenth of
    `resolution`). Quantum: a twentieth of `resolution` (10 um without clustering). Halves the bytes of float32/uint32 buffers and compresses far better; the
    node carrying the mesh scales it back by the quantum (uniform, so normals stay right)."""
    import meshcat.geometry as mg
    import umsgpack

    if len(vertices) == 0 or len(vertices) > 65535:
        return None
    # A twentieth of the clustering cell (0.1 mm at the default 2 mm) is invisible and keeps
    # the integers small, which is what makes them compress.
    finest = float(np.max(np.abs(vertices))) / 32767.0
    quantum = max(finest, 0.05 * resolution if resolution else 1e-5)
    if finest == 0.0 or finest > 0.1 * (resolution or 1e-3):
        return None
    positions = np.round(vertices / quantum).astype(np.int16)
    indices = np.asarray(faces, dtype=np.uint16)

    class QuantizedMesh(mg.Geometry):
        def lower(self, object_data):
            # msgpack-lite's typed-array extension types: 0x13 Int16Array, 0x14 Uint16Array.
            return {"uuid": self.uuid, "type": "BufferGeometry", "data": {
                "attributes": {"position": {
                    "itemSize": 3, "type": "Int16Array", "normalized": False,
                    "array": umsgpack.Ext(0x13, positions.tobytes())}},
                "index": {"itemSize": 1, "type": "Uint16Array", "normalized": False,
                          "array": umsgpack.Ext(0x14, indices.tobytes())}}}

    return QuantizedMesh(), quantum
