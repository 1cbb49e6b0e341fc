"""The disk cache of base-parameter selections (adaptive_tracking.model.structure_cache): a hit
gives the cold build's selection and regressors bit for bit, a corrupt entry is rebuilt, the key
follows the URDF's content, and the cache root is the compiled backend's (io.disk_cache)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from adaptive_tracking.model import robots, structure_cache
from adaptive_tracking.model.dynamics import DynamicRegressor, JointTerms
from adaptive_tracking.model.kinematics import KinematicRegressor


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    directory = tmp_path / "cache"
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(directory))
    monkeypatch.delenv(structure_cache.SWITCH_ENVIRONMENT, raising=False)
    return directory / "structure"


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


def _entries(directory):
    return sorted(directory.glob("*.npz")) if directory.is_dir() else []


def _build_both(loaded, samples=60):
    dynamic = DynamicRegressor(loaded.model, samples=samples, seed=0, joint_terms=JointTerms())
    kinematic = KinematicRegressor(loaded.model, loaded.frame_id, loaded.task_rows,
                                   unknown_tool_offset=True, samples=samples, seed=0)
    return dynamic, kinematic


def _assert_same(first, second, loaded):
    for a, b in zip(first, second):
        assert np.array_equal(a.base_indices, b.base_indices)
        assert np.array_equal(a.dependent_indices, b.dependent_indices)
        assert a.E.dtype == b.E.dtype and np.array_equal(a.E, b.E)  # bit for bit
        assert a.parameter_names == b.parameter_names
    rng = np.random.default_rng(3)
    q = pin.randomConfiguration(loaded.model)
    dq, v, a = rng.standard_normal((3, loaded.model.nv))
    assert np.array_equal(first[0].regressor(q, dq, v, a), second[0].regressor(q, dq, v, a))
    theta = first[1].base_parameters()
    assert np.array_equal(first[1].regressor(q, dq), second[1].regressor(q, dq))
    assert np.array_equal(first[1].jacobian(q, theta), second[1].jacobian(q, theta))


def test_a_hit_is_bit_identical_to_a_cold_build(cache_dir, panda, monkeypatch):
    monkeypatch.setenv(structure_cache.SWITCH_ENVIRONMENT, "off")
    cold = _build_both(panda)
    assert _entries(cache_dir) == []  # off: nothing written
    monkeypatch.delenv(structure_cache.SWITCH_ENVIRONMENT)
    written = _build_both(panda)
    entries = _entries(cache_dir)
    assert len(entries) == 2  # the dynamic and the kinematic selection
    stamps = [path.stat().st_mtime_ns for path in entries]
    calls = []
    original = structure_cache.STORE.store
    monkeypatch.setattr(structure_cache.STORE, "store",
                        lambda *args: calls.append(args) or original(*args))
    hit = _build_both(panda)
    assert calls == []  # read, not rebuilt
    assert [path.stat().st_mtime_ns for path in entries] == stamps
    _assert_same(cold, written, panda)
    _assert_same(cold, hit, panda)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong shape"])
def test_a_corrupt_entry_is_rebuilt(cache_dir, panda, damage):
    cold = _build_both(panda)
    for path in _entries(cache_dir):
        if damage == "garbage":
            path.write_bytes(b"not an npz file")
        elif damage == "truncated":
            path.write_bytes(path.read_bytes()[:200])
        else:
            with np.load(path) as entry:
                arrays = dict(entry)
            np.savez(path, base=arrays["base"][:-1], dependent=arrays["dependent"], E=arrays["E"])
    rebuilt = _build_both(panda)
    _assert_same(cold, rebuilt, panda)
    for path in _entries(cache_dir):  # rewritten whole
        with np.load(path) as entry:
            assert set(entry.files) == {"base", "dependent", "E"}
    _assert_same(cold, _build_both(panda), panda)


def test_the_key_follows_the_urdf_content_and_the_settings(tmp_path, panda):
    text = panda.spec.urdf_path.read_text()
    same = tmp_path / "same.urdf"
    same.write_text(text)
    heavier = tmp_path / "heavier.urdf"
    marker = '<mass value="'
    start = text.index(marker) + len(marker)
    end = text.index('"', start)
    heavier.write_text(text[:start] + repr(float(text[start:end]) + 0.25) + text[end:])
    assert heavier.read_text() != text
    digests = {name: structure_cache.model_digest(pin.buildModelFromUrdf(str(path)), "dynamic")
               for name, path in (("nominal", panda.spec.urdf_path), ("same", same),
                                  ("heavier", heavier))}
    assert digests["nominal"] == digests["same"]  # content, not the file's name or place
    assert digests["heavier"] != digests["nominal"]
    model = pin.buildModelFromUrdf(str(same))
    assert structure_cache.model_digest(model, "dynamic", 300) != \
        structure_cache.model_digest(model, "dynamic", 301)
    model.jointPlacements[2].translation += np.array([0.0, 0.0, 1e-9])
    assert structure_cache.model_digest(model, "dynamic") != digests["same"]


def test_the_structure_cache_lives_beside_the_compiled_loops(tmp_path, monkeypatch):
    from adaptive_tracking.compiled import cache as compiled_cache
    from adaptive_tracking.io.disk_cache import cache_root

    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "here"))
    assert compiled_cache.cache_root() == tmp_path / "here"
    assert cache_root("structure") == tmp_path / "here" / "structure"
    monkeypatch.delenv("ADAPTIVE_TRACKING_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root("structure") == tmp_path / "xdg" / "adaptive_tracking" / "structure"
    assert compiled_cache.cache_root() == tmp_path / "xdg" / "adaptive_tracking" / "compiled"


def test_an_unwritable_cache_is_skipped(tmp_path, monkeypatch, panda):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(blocker))  # cannot hold folders
    built = _build_both(panda)
    assert built[0].n_base > 0 and built[1].n_base > 0
