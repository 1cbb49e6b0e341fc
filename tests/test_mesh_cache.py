"""The disk cache of a replay's mesh buffers (adaptive_tracking.viz.meshes.mesh_buffers): a hit
gives the cold buffers bit for bit, the key follows the mesh file's content, a damaged entry is
rebuilt."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.viz import meshes, scene


@pytest.fixture(scope="module")
def mesh_objects():
    drawn = scene.display_robot(robots.resolve_robot("ur5"))
    objects = [g for g in drawn.visual.geometryObjects if g.meshPath]
    assert objects
    return drawn, objects  # the DisplayRobot keeps the geometry objects alive


def _buffers(objects):
    meshes._MESH_CACHE.clear()
    return [meshes.mesh_buffers(g, scene.DEFAULT_MESH_RESOLUTION) for g in objects]


def test_a_disk_hit_is_bit_identical_and_a_damaged_entry_is_rebuilt(tmp_path, monkeypatch,
                                                                    mesh_objects):
    _, objects = mesh_objects
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path))
    cold = _buffers(objects)
    entries = sorted((tmp_path / "meshes").glob("*.npz"))
    assert len(entries) == len({(g.meshPath, tuple(g.meshScale)) for g in objects})
    monkeypatch.setattr(meshes, "simplify_mesh", lambda *args: pytest.fail("rebuilt"))
    hit = _buffers(objects)
    for (v0, f0), (v1, f1) in zip(cold, hit):
        assert v0.dtype == v1.dtype and np.array_equal(v0, v1)
        assert f0.dtype == f1.dtype and np.array_equal(f0, f1)
    monkeypatch.undo()
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path))
    with np.load(entries[0]) as entry:
        vertices, faces = entry["vertices"], entry["faces"]
    np.savez(entries[0], vertices=vertices, faces=faces + np.uint32(len(vertices)))
    again = _buffers(objects)
    for (v0, f0), (v1, f1) in zip(cold, again):
        assert np.array_equal(v0, v1) and np.array_equal(f0, f1)


def test_the_key_follows_the_file_content(tmp_path):
    first, second = tmp_path / "a.stl", tmp_path / "b.stl"
    first.write_bytes(b"solid a")
    second.write_bytes(b"solid a")
    scale = (1.0, 1.0, 1.0)
    assert meshes._disk_key(str(first), scale, 0.002) == meshes._disk_key(str(second), scale, 0.002)
    second.write_bytes(b"solid b")
    assert meshes._disk_key(str(first), scale, 0.002) != meshes._disk_key(str(second), scale, 0.002)
    assert meshes._disk_key(str(first), scale, 0.002) != meshes._disk_key(str(first), scale, None)
    assert meshes._disk_key(str(tmp_path / "missing.stl"), scale, 0.002) is None
