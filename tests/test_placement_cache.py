"""Placements of repeated scenarios from the cache (adaptive_tracking.scenario.placement_cache):
a hit (in memory or on disk) is the cold placement bit for bit, trajectories included; the key
follows the true arm's kinematics (tool offset, lengths) and not its payload; a corrupt entry
is rebuilt."""

from __future__ import annotations

import numpy as np
import pytest

from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.scenario import placement_cache
from adaptive_tracking.scenario.placement import TaskKinematics


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    directory = tmp_path / "cache"
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(directory))
    monkeypatch.delenv("ADAPTIVE_TRACKING_STRUCTURE_CACHE", raising=False)
    monkeypatch.setattr(placement_cache, "_MEMORY", {})
    return directory / "placement"


def _config(**changes):
    fields = {"robot": "ur5", "duration": 1.0, "payload": 0.5, "tool_offset": (0.0, 0.0, 0.05),
              "param_error": 0.2}
    fields.update(changes)
    return ScenarioConfig(**fields)


def _assert_same_placement(a, b):
    for name in ("q_rest", "q0", "dq0", "x0", "center"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.path.t, b.path.t) and np.array_equal(a.path.q, b.path.q)
    assert (a.path.min_singular_value, a.path.min_singular_time, a.path.singular_threshold) == \
        (b.path.min_singular_value, b.path.min_singular_time, b.path.singular_threshold)
    for t in np.linspace(0.0, 2.0, 41):
        for first, second in ((a.reference.sample(t), b.reference.sample(t)),
                              (a.base_trajectory.sample(t), b.base_trajectory.sample(t))):
            for field in ("x", "dx", "ddx"):
                assert np.array_equal(getattr(first, field), getattr(second, field))


def test_a_hit_is_the_cold_placement_bit_for_bit(cache_dir, monkeypatch):
    monkeypatch.setenv("ADAPTIVE_TRACKING_STRUCTURE_CACHE", "off")
    cold = build_scenario(_config())
    assert not cache_dir.exists()
    monkeypatch.delenv("ADAPTIVE_TRACKING_STRUCTURE_CACHE")
    first = build_scenario(_config())
    assert "cached" not in first.placement.search
    assert len(list(cache_dir.glob("*.npz"))) == 1
    calls = []
    monkeypatch.setattr(placement_cache, "place_trajectory",
                        lambda *args, **kwargs: calls.append(args))
    from_memory = build_scenario(_config())
    monkeypatch.setattr(placement_cache, "_MEMORY", {})
    from_disk = build_scenario(_config())
    assert calls == []  # neither searched again
    for hit in (from_memory, from_disk):
        assert hit.placement.search == {**cold.placement.search, "cached": True,
                                        "seconds": first.placement.search["seconds"]}
        _assert_same_placement(cold.placement, hit.placement)
        assert hit.meta["q0"] == cold.meta["q0"]
    short_cold, short_hit = cold.simulate(duration=0.05), from_disk.simulate(duration=0.05)
    assert np.array_equal(short_cold.q, short_hit.q)


def test_the_key_follows_the_kinematics_not_the_payload(cache_dir):
    def key(config):
        scenario = build_scenario(config)
        kinematics = TaskKinematics(scenario.plant)
        arguments = {"kind": config.trajectory, "size": config.size}
        return placement_cache.placement_key(kinematics, "ur5", arguments)

    reference = key(_config())
    assert key(_config(payload=1.5, param_error=0.1)) == reference  # kinematics unchanged
    assert key(_config(tool_offset=(0.0, 0.0, 0.06))) != reference
    assert key(_config(length_perturbation=0.05, seed=3)) != reference


def test_a_corrupt_entry_is_rebuilt(cache_dir, monkeypatch):
    cold = build_scenario(_config())
    (entry,) = cache_dir.glob("*.npz")
    with np.load(entry) as stored:
        arrays = dict(stored)
    arrays["q0"] = arrays["q0"][:-1]
    np.savez(entry, **arrays)
    monkeypatch.setattr(placement_cache, "_MEMORY", {})
    rebuilt = build_scenario(_config())
    assert "cached" not in rebuilt.placement.search  # searched again, then stored whole
    _assert_same_placement(cold.placement, rebuilt.placement)
    entry.write_bytes(b"garbage")
    monkeypatch.setattr(placement_cache, "_MEMORY", {})
    _assert_same_placement(cold.placement, build_scenario(_config()).placement)


def test_a_ready_pose_placement_serves_every_seed(cache_dir, monkeypatch):
    first = build_scenario(_config(seed=1))
    assert first.placement.search["rest_posture"] == "ready pose"
    calls = []
    monkeypatch.setattr(placement_cache, "place_trajectory",
                        lambda *args, **kwargs: calls.append(args))
    other_draw = build_scenario(_config(seed=2, payload=1.2))
    assert calls == [] and other_draw.placement.search["cached"] is True
    _assert_same_placement(first.placement, other_draw.placement)
