"""The disk cache of a URDF's visual geometry model (adaptive_tracking.viz.visual_cache): a hit
gives what pinocchio.buildGeomFromUrdf gives (objects, placements, shapes, colours, and each
mesh's triangles through its placeholder) without reading the meshes; the key follows the URDF's
content; a damaged entry, or one whose mesh file went away, is rebuilt from the URDF."""

from __future__ import annotations

import shutil

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.model import robots
from adaptive_tracking.viz import meshes, scene, visual_cache


def _urdf(tmp_path, mesh: str, color: str = "0.2 0.4 0.6 1") -> str:
    """Two links: a box and a cylinder on the first, a sphere and a mesh on the second."""
    text = f"""<robot name="two">
  <material name="paint"><color rgba="{color}"/></material>
  <link name="base"/>
  <link name="a">
    <visual><origin xyz="0 0 0.1" rpy="0.1 0 0"/><geometry><box size="0.1 0.2 0.3"/></geometry>
      <material name="paint"/></visual>
    <visual><origin xyz="0 0.05 0"/><geometry><cylinder radius="0.02" length="0.4"/></geometry>
      </visual>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="b">
    <visual><geometry><sphere radius="0.05"/></geometry></visual>
    <visual><origin xyz="0.01 0 0.02"/><geometry><mesh filename="{mesh}" scale="1 1 2"/></geometry></visual>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
</robot>
"""
    path = tmp_path / "two.urdf"
    path.write_text(text)
    return path


@pytest.fixture()
def two_link(tmp_path, monkeypatch):
    """(URDF path, its model) with a mesh copied next to it; the cache in tmp_path/cache."""
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    ur5 = scene.display_robot(robots.resolve_robot("ur5"))
    source = next(g.meshPath for g in ur5.visual.geometryObjects if g.meshPath)
    mesh = tmp_path / ("link" + source[source.rfind("."):])
    shutil.copyfile(source, mesh)
    urdf = _urdf(tmp_path, str(mesh))
    return urdf, pin.buildModelFromUrdf(str(urdf))


def _built(model, urdf):
    return pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL)


def _triangles(item):
    meshes._MESH_CACHE.clear()
    return meshes.mesh_buffers(item, None)


def _assert_same(expected, got):
    assert len(got.geometryObjects) == len(expected.geometryObjects) == 4
    for a, b in zip(expected.geometryObjects, got.geometryObjects):
        assert (a.name, a.parentJoint, a.parentFrame, a.meshPath) == \
            (b.name, b.parentJoint, b.parentFrame, b.meshPath)
        assert type(a.geometry) is type(b.geometry)
        assert np.array_equal(a.placement.homogeneous, b.placement.homogeneous)
        assert np.array_equal(a.meshScale, b.meshScale)
        assert np.array_equal(a.meshColor, b.meshColor)
        kind = type(a.geometry).__name__
        if kind == "Box":
            assert np.array_equal(a.geometry.halfSide, b.geometry.halfSide)
        elif kind in ("Sphere", "Cylinder"):
            assert a.geometry.radius == b.geometry.radius
            if kind == "Cylinder":
                assert a.geometry.halfLength == b.geometry.halfLength
        else:  # the mesh: a placeholder whose triangles come from its file, bit for bit
            for first, second in zip(_triangles(a), _triangles(b)):
                assert first.dtype == second.dtype and np.array_equal(first, second)


def test_a_hit_is_what_pinocchio_builds_without_reading_the_meshes(two_link, tmp_path,
                                                                   monkeypatch):
    urdf, model = two_link
    first = visual_cache.visual_geometry(model, urdf, ())
    key = visual_cache.geometry_key(urdf, ())
    assert (tmp_path / "cache" / "visuals" / f"{key}.npz").is_file()
    monkeypatch.setattr(pin, "buildGeomFromUrdf", lambda *args, **kw: pytest.fail("rebuilt"))
    hit = visual_cache.visual_geometry(model, urdf, ())
    assert hit.geometryObjects[3].geometry.num_tris == 0  # the meshes were not read
    monkeypatch.undo()
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    _assert_same(_built(model, urdf), first)
    _assert_same(_built(model, urdf), hit)


def test_the_key_follows_the_urdf_content(two_link, tmp_path, monkeypatch):
    urdf, _ = two_link
    original = visual_cache.geometry_key(urdf, ())
    assert visual_cache.geometry_key(urdf, ()) == original
    mesh = str(next(tmp_path.glob("link.*")))
    _urdf(tmp_path, mesh, color="0.2 0.4 0.6 0.5")  # one colour changed
    key = visual_cache.geometry_key(urdf, ())
    assert key != original
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    copy = shutil.copyfile(urdf, elsewhere / urdf.name)  # the same bytes elsewhere: one entry
    assert visual_cache.geometry_key(copy, ()) == key
    # absolute mesh names: the package folders and the working folder do not matter
    assert visual_cache.geometry_key(urdf, (elsewhere,)) == key
    monkeypatch.chdir(elsewhere)
    assert visual_cache.geometry_key(urdf, ()) == key
    # relative and package:// names: they do
    relative = _urdf(elsewhere, "link.stl")
    in_here = visual_cache.geometry_key(relative, ())
    monkeypatch.chdir(tmp_path)
    assert visual_cache.geometry_key(relative, ()) != in_here
    packaged = _urdf(elsewhere, "package://two/link.stl")
    assert visual_cache.geometry_key(packaged, (tmp_path,)) != visual_cache.geometry_key(
        packaged, (elsewhere,))
    assert visual_cache.geometry_key(tmp_path / "missing.urdf", ()) is None


@pytest.mark.parametrize("damage", ["truncated", "joint out of range", "missing field",
                                    "mesh file gone"])
def test_a_damaged_entry_is_rebuilt_not_trusted(two_link, tmp_path, monkeypatch, damage):
    urdf, model = two_link
    visual_cache.visual_geometry(model, urdf, ())
    entry = tmp_path / "cache" / "visuals" / f"{visual_cache.geometry_key(urdf, ())}.npz"
    with np.load(entry) as archive:
        arrays = {name: archive[name] for name in archive.files}
    if damage == "truncated":
        entry.write_bytes(entry.read_bytes()[:100])
    elif damage == "joint out of range":
        arrays["parent_joints"][0] = model.njoints
        np.savez(entry, **arrays)
    elif damage == "missing field":
        del arrays["colors"]
        np.savez(entry, **arrays)
    else:
        moved = tmp_path / "moved"
        moved.mkdir()
        mesh = next(p for p in tmp_path.iterdir() if p.name.startswith("link."))
        mesh.rename(moved / mesh.name)
        # the URDF now names a missing file: pinocchio's own rebuild says so
        with pytest.raises((ValueError, RuntimeError, OSError)):
            visual_cache.visual_geometry(model, urdf, ())
        return
    calls = []
    build = pin.buildGeomFromUrdf
    monkeypatch.setattr(pin, "buildGeomFromUrdf", lambda *a, **k: calls.append(1) or build(*a, **k))
    rebuilt = visual_cache.visual_geometry(model, urdf, ())
    assert calls == [1]
    _assert_same(_built(model, urdf), rebuilt)
    with np.load(entry) as archive:  # stored again, whole
        assert set(archive.files) == set(arrays) | ({"colors"} if damage == "missing field" else set())
        assert archive["parent_joints"].max() < model.njoints


def test_a_replay_of_a_cached_robot_draws_the_same_meshes(two_link, tmp_path):
    """display_robot on a hit draws every mesh with the triangles of the URDF's files."""
    urdf, model = two_link
    spec = robots.resolve_robot(str(urdf), frame="b")
    cold = scene.display_robot(spec)
    warm = scene.display_robot(spec)
    _assert_same(cold.visual, warm.visual)
