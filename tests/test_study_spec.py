"""Study specs: issue 13's example parses and expands as written, and every malformed spec is
refused with one line naming the file, the key and the bad value."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from adaptive_tracking.exceptions import StudySpecError
from adaptive_tracking.study import expand, load_spec, parse_spec
from adaptive_tracking.study.spec import DEFAULT_PHYSICS

ROOT = Path(__file__).resolve().parents[1]

# Issue 13's spec, verbatim.
ISSUE_SPEC = """\
[study]
name = "payload-and-friction"
seed = 0
duration = 10.0
samples = 20            # draws per robot x controller cell

[[study.robots]]
robot = "panda"
[[study.robots]]
robot = "ur5"

[study.controllers]
names = ["abttc", "ajac"]

[study.factors]
payload = { uniform = [0.0, 2.0] }         # kg
tool_offset = { uniform = [[0, 0, 0], [0, 0, 0.15]] }   # m, per axis
param_error = { choice = [0.1, 0.3] }
friction = { choice = [0.0, 0.5] }         # Coulomb N m on every joint
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_issue_example_expands_as_written(tmp_path):
    spec = load_spec(write(tmp_path, ISSUE_SPEC))
    assert (spec.name, spec.seed, spec.duration, spec.samples) == ("payload-and-friction", 0,
                                                                   10.0, 20)
    cases = expand(spec)
    assert len(cases) == 80
    cells = {(c.robot, c.controller) for c in cases}
    assert cells == {(r, c) for r in ("panda", "ur5") for c in ("abttc", "ajac")}
    for robot, controller in cells:
        draws = sorted(c.draw for c in cases if (c.robot, c.controller) == (robot, controller))
        assert draws == list(range(20))
    for case in cases:
        config = case.config
        assert config.robot == case.robot and config.controller == case.controller
        assert config.duration == 10.0 and config.seed == case.seed
        assert 0.0 <= config.payload <= 2.0
        x, y, z = config.tool_offset
        assert x == 0.0 and y == 0.0 and 0.0 <= z <= 0.15
        assert config.param_error in (0.1, 0.3)
        # friction: the truth's Coulomb N m on every joint, as `run --friction C` states it
        assert config.friction in ("0.0", "0.5")
        # physics as `run` has it for arms
        for name, value in DEFAULT_PHYSICS.items():
            assert getattr(config, name) == value
        assert config.plant == "pinocchio"
        values = dict(case.factors)
        assert values["payload"] == config.payload
        assert values["tool_offset"] == config.tool_offset
    # the draws really vary: 20 payloads per robot, both choices met
    panda = [c for c in cases if c.robot == "panda" and c.controller == "abttc"]
    assert len({c.config.payload for c in panda}) == 20
    assert {c.config.param_error for c in panda} == {0.1, 0.3}
    assert {c.config.friction for c in panda} == {"0.0", "0.5"}


def test_shipped_example_is_the_issue_spec():
    shipped = load_spec(ROOT / "benchmarks/studies/payload-and-friction.toml")
    issue = parse_spec(ISSUE_SPEC)
    assert [c.case_id for c in expand(shipped)] == [c.case_id for c in expand(issue)]
    assert len(expand(load_spec(ROOT / "benchmarks/studies/panda-ur5-400.toml"))) == 400


def test_urdf_path_robot_is_relative_to_the_spec_and_needs_its_frame(tmp_path):
    shutil.copy(ROOT / "urdf/space_robot_2link.urdf", tmp_path / "arm.urdf")
    spec = load_spec(write(tmp_path, """
[study]
samples = 1
[[study.robots]]
robot = "arm.urdf"
frame = "end_effector"
task = "xy"
[study.controllers]
names = ["abttc"]
"""))
    (case,) = expand(spec)
    assert case.robot == "arm.urdf" and case.frame == "end_effector"
    assert case.config.robot == str((tmp_path / "arm.urdf").resolve())
    assert spec.name == "spec"  # the file's stem by default
    with pytest.raises(StudySpecError, match=r"spec\.toml: study\.robots\[0\]\.robot: 'arm.urdf'"
                                             r".*needs --frame"):
        load_spec(write(tmp_path, '[study]\n[[study.robots]]\nrobot = "arm.urdf"\n'))


@pytest.mark.parametrize("body, key, detail", [
    ('[[study.robots]]\nrobot = "pandaa"', r"study\.robots\[0\]\.robot", "unknown robot 'pandaa'"),
    ('[[study.robots]]\nrobot = "panda"\n[study.controllers]\nnames = ["pid"]',
     r"study\.controllers\.names\[0\]", "unknown value 'pid'"),
    ('samples = 0\n[[study.robots]]\nrobot = "panda"', r"study\.samples",
     "integer >= 1, got 0"),
    ('duration = -1.0\n[[study.robots]]\nrobot = "panda"', r"study\.duration", "-1.0"),
    ('sample = 3\n[[study.robots]]\nrobot = "panda"', r"study\.sample", "unknown key"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\nmass = { uniform = [0, 1] }',
     r"study\.factors\.mass", "unknown factor"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\npayload = { uniform = [2.0, 0.0] }',
     r"study\.factors\.payload\.uniform", r"low must be <= high, got \[2.0, 0.0\]"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\npayload = { uniform = [-1.0, 1.0] }',
     r"study\.factors\.payload\.uniform\[0\]", r"must be in \[0, inf\], got -1.0"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\npayload = 1.0',
     r"study\.factors\.payload", r"distribution table.*got 1.0.*\[study.scenario\]"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\ndisturbance = { uniform = [0, 1] }',
     r"study\.factors\.disturbance\.uniform", "takes strings"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\ndisturbance = { choice = ["loud"] }',
     r"study\.factors\.disturbance\.choice\[0\]", "unknown value 'loud'"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\ntool_offset = { uniform = [0, 0.1] }',
     r"study\.factors\.tool_offset\.uniform\[0\]", "list of 3 numbers, got 0"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\ngains = { zeta = { uniform = [1, 2] } }',
     r"study\.factors\.gains\.zeta", "no controller of the study has a gain 'zeta'"),
    (('[[study.robots]]\nrobot = "panda"\n[study.factors]\npayload = { normal = { mean = 1.0, '
     'std = 0.5 } }'), r"study\.factors\.payload", "add clip"),
    ('[[study.robots]]\nrobot = "panda"\n[study.factors]\ncamera_rate = { choice = [100.0] }',
     r"study\.scenario\.rate", "needs a sampled-data controller"),
    (('[[study.robots]]\nrobot = "panda"\n[study.factors]\npayload = { choice = [1.0] }\n'
     '[study.scenario]\npayload = 2.0'), r"study\.scenario\.payload", "is also a factor"),
    ('[[study.robots]]\nrobot = "panda"\n[study.scenario]\nprojection = "yes"',
     r"study\.scenario\.projection", "true or false, got 'yes'"),
])
def test_bad_specs_are_refused_naming_file_key_and_value(tmp_path, body, key, detail):
    path = write(tmp_path, "[study]\n" + body + "\n")
    with pytest.raises(StudySpecError) as caught:
        load_spec(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert pytest.importorskip("re").search(f"{key}: .*{detail}", message), message


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(StudySpecError, match=r"spec\.toml: not valid TOML"):
        load_spec(write(tmp_path, "[study\nname = 1"))
    with pytest.raises(StudySpecError, match="nope.toml not found"):
        load_spec(tmp_path / "nope.toml")
    with pytest.raises(StudySpecError, match=r"spec\.toml: other: unknown top-level key"):
        load_spec(write(tmp_path, "[other]\n"))
    with pytest.raises(StudySpecError, match=r"spec\.toml: study: missing"):
        load_spec(write(tmp_path, "# nothing\n"))


def test_fixed_settings_gains_and_grid(tmp_path):
    spec = load_spec(write(tmp_path, """
[study]
samples = 2
[[study.robots]]
robot = "space_robot_2link"
[study.controllers]
names = ["abttc", "ajac"]
gains = { abttc = { eta = 123.0 } }
[study.factors]
disturbance = { grid = ["none", "paper"] }
gains = { k_p = { choice = [5.0, 7.0] } }
[study.scenario]
rate = 500.0
projection = false
friction = "1,0.5"
bounds = { length_fraction = 0.2 }
"""))
    cases = expand(spec)
    assert len(cases) == 2 * 2 * 2  # samples x grid points x controllers
    for case in cases:
        config = case.config
        assert config.rate == 500.0 and config.projection is False
        assert config.friction == "1,0.5" and config.bounds == (("length_fraction", 0.2),)
        gains = dict(config.gains)
        if case.controller == "abttc":
            assert gains["eta"] == 123.0
        assert "eta" not in gains or case.controller == "abttc"
    # grid points are crossed and share the sample's random values (common random numbers)
    abttc = sorted((c for c in cases if c.controller == "abttc"), key=lambda c: c.draw)
    assert [c.config.disturbance for c in abttc] == ["none", "none", "paper", "paper"]
    assert abttc[0].seed == abttc[2].seed and abttc[1].seed == abttc[3].seed
    assert abttc[0].seed != abttc[1].seed
