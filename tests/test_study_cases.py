"""Study cases: deterministic seeds, pairing across controllers, per-factor streams and content
hashes that change exactly when a case's run changes."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from adaptive_tracking import __version__
from adaptive_tracking.study import expand, parse_spec
from adaptive_tracking.study.cases import SCHEMA_VERSION, case_id, robot_key, stable_key

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
[study]
name = "pairing"
seed = 7
duration = 0.5
samples = 40
[[study.robots]]
robot = "space_robot_2link"
[[study.robots]]
robot = "ur5"
[study.controllers]
names = ["abttc", "ajac"]
[study.factors]
payload = { uniform = [0.5, 1.5] }
tool_offset = { uniform = [[0, -0.1, 0], [0.1, 0, 0.2]] }
param_error = { choice = [0.1, 0.2, 0.3] }
"""


def test_expansion_is_deterministic_and_paired():
    cases = expand(parse_spec(SPEC))
    again = expand(parse_spec(SPEC))
    assert [dataclasses.astuple(c) for c in cases] == [dataclasses.astuple(c) for c in again]
    assert len(cases) == 2 * 40 * 2 and len({c.case_id for c in cases}) == len(cases)
    by_draw: dict = {}
    for case in cases:
        by_draw.setdefault((case.robot, case.draw), []).append(case)
    for members in by_draw.values():
        abttc, ajac = sorted(members, key=lambda c: c.controller)
        assert (abttc.controller, ajac.controller) == ("abttc", "ajac")
        # the same draw: same factor values, same seed, same config but for the controller
        assert abttc.factors == ajac.factors and abttc.seed == ajac.seed
        assert dataclasses.replace(abttc.config, controller="ajac") == ajac.config
    seeds = [c.seed for c in cases if c.controller == "abttc"]
    assert len(set(seeds)) == len(seeds)  # every draw of every robot has its own seed


def test_seeds_and_values_come_from_the_documented_seed_sequences():
    spec = parse_spec(SPEC)
    cases = [c for c in expand(spec) if c.controller == "abttc"]
    for case in cases:
        entry = next(r for r in spec.robots if r.label == case.robot)
        key = stable_key(json.dumps([entry.label, entry.frame, entry.task]))
        assert robot_key(entry) == key
        expected_seed = np.random.SeedSequence([7, key, case.sample]).generate_state(1)[0]
        assert case.seed == int(expected_seed)
        rng = np.random.default_rng(np.random.SeedSequence([7, key, case.sample,
                                                            stable_key("payload")]))
        assert dict(case.factors)["payload"] == 0.5 + 1.0 * rng.random()
    # the draws follow their distributions (80 draws: loose but failing bounds)
    payloads = np.array([dict(c.factors)["payload"] for c in cases])
    tools = np.array([dict(c.factors)["tool_offset"] for c in cases])
    assert payloads.min() >= 0.5 and payloads.max() <= 1.5 and abs(payloads.mean() - 1.0) < 0.1
    assert np.all(tools >= [0, -0.1, 0]) and np.all(tools <= [0.1, 0, 0.2])
    assert np.all(np.ptp(tools, axis=0) > [0.07, 0.07, 0.14])  # every axis drawn on its own
    assert {dict(c.factors)["param_error"] for c in cases} == {0.1, 0.2, 0.3}


def test_adding_a_factor_or_reordering_robots_keeps_the_other_draws():
    base = expand(parse_spec(SPEC))
    more = expand(parse_spec(SPEC + 'friction = { uniform = [0.0, 1.0] }\n'))
    for a, b in zip(base, more):
        assert dict(b.factors)["payload"] == dict(a.factors)["payload"]
        assert dict(b.factors)["tool_offset"] == dict(a.factors)["tool_offset"]
        assert a.seed == b.seed and a.case_id != b.case_id  # the run changed: a new hash
    swapped = SPEC.replace('robot = "space_robot_2link"', 'robot = "TMP"').replace(
        'robot = "ur5"', 'robot = "space_robot_2link"').replace('robot = "TMP"', 'robot = "ur5"')
    assert {c.case_id for c in expand(parse_spec(swapped))} == {c.case_id for c in base}


def test_case_id_is_the_sha256_of_the_canonical_definition():
    case = expand(parse_spec(SPEC))[0]
    definition = {"schema": SCHEMA_VERSION, "version": __version__,
                  "config": json.loads(json.dumps(dataclasses.asdict(case.config)))}
    text = json.dumps(definition, sort_keys=True, separators=(",", ":"))
    assert case.case_id == hashlib.sha256(text.encode()).hexdigest()
    # the study's name and the case's position are not part of it
    renamed = expand(parse_spec(SPEC.replace('"pairing"', '"other"')))[0]
    assert renamed.case_id == case.case_id
    assert case_id(dataclasses.replace(case.config, duration=0.6)) != case.case_id


def test_case_ids_do_not_depend_on_the_process():
    script = ("from adaptive_tracking.study import expand, parse_spec; import sys; "
              "print(','.join(c.case_id for c in expand(parse_spec(sys.stdin.read()))))")
    ids = []
    for hash_seed in ("1", "2"):
        done = subprocess.run([sys.executable, "-c", script], input=SPEC, capture_output=True,
                              text=True, check=True, cwd=ROOT,
                              env={**os.environ, "PYTHONHASHSEED": hash_seed,
                                   "PYTHONPATH": str(ROOT)})
        ids.append(done.stdout.strip())
    assert ids[0] == ids[1] == ",".join(c.case_id for c in expand(parse_spec(SPEC)))


def test_a_urdf_path_robot_hashes_its_file(tmp_path):
    shutil.copy(ROOT / "urdf/space_robot_2link.urdf", tmp_path / "arm.urdf")
    text = ('[study]\nsamples = 1\n[[study.robots]]\nrobot = "arm.urdf"\nframe = "end_effector"\n'
            'task = "xy"\n[study.controllers]\nnames = ["abttc"]\n')
    (tmp_path / "spec.toml").write_text(text)
    from adaptive_tracking.study import load_spec

    before = expand(load_spec(tmp_path / "spec.toml"))[0].case_id
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    os.utime(urdf, ns=(urdf.stat().st_atime_ns, urdf.stat().st_mtime_ns + 10**9))
    after = expand(load_spec(tmp_path / "spec.toml"))[0].case_id
    assert before != after


def test_the_controllers_of_a_draw_are_submitted_a_block_apart():
    """Dask's submission order: every case once; the controllers of a draw (which share its
    placement) at least a block of draws apart, so that two workers do not compute the same
    placement at once; each block of draws complete (paired) before the next starts."""
    from adaptive_tracking.study.dask_executor import SHARED_BLOCK, submission_order

    cases = expand(parse_spec(SPEC))
    ordered = submission_order(cases, threads=2)
    assert sorted(c.case_id for c in ordered) == sorted(c.case_id for c in cases)
    position = {c.case_id: i for i, c in enumerate(ordered)}
    for first, second in zip(cases[::2], cases[1::2]):
        assert (first.robot, first.draw) == (second.robot, second.draw)
        gap = position[second.case_id] - position[first.case_id]
        assert gap == SHARED_BLOCK  # the first controller of each draw in the block, then the second
    block = 2 * SHARED_BLOCK
    for start in range(0, len(ordered), block):  # 40 draws per robot: whole blocks
        draws = {(c.robot, c.draw) for c in ordered[start:start + block]}
        assert len(draws) == SHARED_BLOCK
    wide = submission_order(cases, threads=16)  # many workers: blocks of 2 x 16 draws
    assert [c.controller for c in wide[:32]] == ["abttc"] * 32
