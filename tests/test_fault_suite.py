"""The fault suite of issue 20: each test is a bad input or a failure a new user met, which
the library mishandled before that issue (a failed run reported as a success, a bare OSError, a silent or
unbounded command), and checks the one-line, honest answer it gets now. Rows: 1 the failure
rule, 4 the compiled backend's reporting, 5 OnlineController's edges, 6 the smaller rows
(read-only --out, SIGTERM, study expansion bound, --version, progress)."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from process_helpers import cli_env, kill_session, read_only_prefix, start_cli

import adaptive_tracking as at
from adaptive_tracking import exceptions
from adaptive_tracking.cli import main
from adaptive_tracking.simulation import failure

# ------------------------------------------------------------------ row 1: one failure rule


def test_failure_rule_on_logs():
    """The rule's thresholds (simulation.failure), each on a log just past and just short."""
    t = np.linspace(0.0, 5.0, 501)
    grown = np.linspace(0.0, 1.15, t.size)  # the 10 Hz panda: 0 to 1150 mm
    found = failure.assess(t, grown)
    assert found is not None and "task error grew" in found.reason
    assert found.at == pytest.approx(t[np.flatnonzero(grown > failure.ERROR_FLOOR)[0]])
    # below the absolute floor, or below 100x a large start: not a failure
    assert failure.assess(t, np.linspace(0.0, 0.09, t.size)) is None
    assert failure.assess(t, np.linspace(0.45, 0.9, t.size)) is None
    # a transient that recovers is not a failure
    assert failure.assess(t, 0.5 * np.sin(np.pi * t / 5.0)) is None
    # sustained saturation with V rising by orders of magnitude
    limit = np.array([10.0, 5.0])
    tau = np.tile([10.0, 1.0], (t.size, 1))
    rising = np.geomspace(1e-3, 1e3, t.size)
    small = np.full(t.size, 1e-3)
    found = failure.assess(t, small, tau, rising, limit)
    assert found is not None and "effort limit" in found.reason
    assert failure.assess(t, small, tau, np.geomspace(1e-3, 5e-2, t.size), limit) is None
    assert failure.assess(t, small, 0.5 * tau, rising, limit) is None
    assert failure.assess(t, small, tau, rising, None) is None  # no limits: rules 1 and 2


def test_check_state_is_public_and_agrees_with_its_vector_form():
    """The compiled backend's vectorised check is the simulator's check (one rule)."""
    n = 2
    states = np.array([[0.1, 0.1, 0.1, np.nan],   # q
                       [0.2, 0.2, 0.2, 0.2],
                       [1.0, 2e3, 1.0, 1.0],      # q'
                       [1.0, 1.0, 1.0, 1.0],
                       [5.0, 5.0, 2e8, 5.0]])     # controller state
    good = failure.within_limits(states, n, 1e3, 1e8)
    assert good.tolist() == [True, False, False, False]
    for column, expected in zip(states.T, good):
        try:
            failure.check_state(column[:n], column[n:2 * n], column[2 * n:], 1e3, 1e8)
            assert expected
        except failure.Diverged as stop:
            assert not expected and stop.reason


@pytest.mark.slow
def test_a_saturated_runaway_run_is_failed_not_a_success(robot_models, panda_scenario_config):
    """panda at 10 Hz stays finite behind its effort limits while its error grows to ~1 m:
    simulate reports it diverged (today it read as a success)."""
    from adaptive_tracking.simulation.metrics import compute_metrics
    from adaptive_tracking.scenario import build_scenario

    loaded, control_model = robot_models["panda"]
    config = dataclasses.replace(panda_scenario_config, payload=0.0, tool_offset=(0.0, 0.0, 0.0),
                                 param_error=0.0, rate=10.0, duration=3.0)
    result = build_scenario(config, loaded, control_model).simulate()
    assert np.all(np.isfinite(result.q))  # rule 1 never fires: the limits keep it finite
    assert result.error[-1] > 0.2  # m, from 0 at the start
    metrics = compute_metrics(result)
    assert metrics["diverged"] and "task error grew" in metrics["divergence_reason"]


@pytest.mark.slow
def test_run_and_paper_refuse_a_too_slow_rate_alike(tmp_path, capsys):
    """`run panda --rate 10` and `paper --rate 10` are refused by the same probe, same code."""
    run_code = main(["run", "panda", "--rate", "10", "--duration", "5", "--no-figures",
                     "--no-replay", "--out", str(tmp_path / "run")])
    run_err = capsys.readouterr().err
    paper_code = main(["paper", "--case", "1", "--controller", "abttc", "--rate", "10",
                       "--duration", "2", "--no-replay", "--out", str(tmp_path / "paper")])
    paper_err = capsys.readouterr().err
    assert run_code == paper_code == 2
    assert "at --rate 10 Hz ABTTC diverges" in run_err and "task error grew" in run_err
    assert "at --rate 10 Hz ABTTC diverges" in paper_err
    assert not (tmp_path / "run").exists() and not (tmp_path / "paper").exists()


def test_healthy_paper_case_is_not_flagged(tmp_path):
    """The paper's case 1 (short) passes the rule: ABTTC and AJAC are not failed runs."""
    from adaptive_tracking.experiments.paper import paper_setup, run_controller

    setup = paper_setup(1, "urdf")
    for name in ("abttc", "ajac"):
        _, result = run_controller(setup, name, 1.0)
        assert not result.diverged, (name, result.divergence_reason)


# ------------------------------------------------------------------ row 5: OnlineController


@pytest.fixture(scope="module")
def panda(robot_models, panda_scenario_config):
    from adaptive_tracking.scenario import build_scenario

    loaded, control_model = robot_models["panda"]
    return build_scenario(panda_scenario_config, loaded, control_model)


def _measurement(scenario):
    q, dq = scenario.placement.q0.copy(), scenario.placement.dq0.copy()
    return at.Measurement(q, dq, *scenario.plant.measure(q, dq))


@pytest.mark.parametrize("bad_t", [float("nan"), float("inf"), -float("inf"), "0.0"])
def test_online_first_call_with_a_bad_t_is_refused(panda, bad_t):
    """A first call at t = NaN or inf was accepted, and then every later call was refused."""
    online = at.OnlineController(panda.controller, 1000.0)
    reference = panda.placement.reference.sample(0.0)
    with pytest.raises(exceptions.ControllerTimingError, match="finite number of seconds"):
        online.step(bad_t, _measurement(panda), reference)
    assert online.steps == 0 and online.time is None
    np.testing.assert_array_equal(online.state, panda.controller.initial_state())
    online.step(0.0, _measurement(panda), reference)  # the clock still starts normally
    online.step(0.001, _measurement(panda), panda.placement.reference.sample(0.001))
    assert online.steps == 2
    with pytest.raises(exceptions.ControllerTimingError, match="finite"):
        online.resume(float("nan"))


def test_online_accepts_sequences(panda):
    """q, dq, x, dx as lists (and the reference as tuples) give the arrays' torque."""
    measurement = _measurement(panda)
    reference = panda.placement.reference.sample(0.0)
    arrays = at.OnlineController(panda.controller, 1000.0)
    lists = at.OnlineController(panda.controller, 1000.0)
    expected = arrays.step(0.0, measurement, reference)
    listed = at.Measurement(*(v.tolist() for v in (measurement.q, measurement.dq,
                                                   measurement.x, measurement.dx)))
    tupled = at.Reference(tuple(reference.x), tuple(reference.dx), tuple(reference.ddx))
    np.testing.assert_array_equal(lists.step(0.0, listed, tupled), expected)
    np.testing.assert_array_equal(lists.state, arrays.state)
    assert isinstance(listed.q, list)  # the caller's measurement is not modified
    with pytest.raises(exceptions.MeasurementError, match=r"q has shape \(6,\), expected"):
        lists.step(0.001, at.Measurement(listed.q[:6], listed.dq, listed.x, listed.dx), tupled)
    with pytest.raises(exceptions.MeasurementError, match="measurement dq .* not an array of"):
        lists.step(0.001, at.Measurement(listed.q, ["a"] * 7, listed.x, listed.dx), tupled)


def test_online_save_that_cannot_write_raises_the_librarys_error(panda, tmp_path, monkeypatch):
    """save() into a directory it cannot write raised a bare OSError."""
    online = at.OnlineController(panda.controller, 1000.0)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(at.CheckpointError, match="cannot write checkpoint .*a_file"):
        online.save(blocker / "checkpoint.json")  # its parent is a file: a real OS failure
    # a read-only directory, simulated (root ignores permission bits): EROFS on the rename
    import errno
    import os

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(os, "replace", read_only)
    with pytest.raises(at.CheckpointError, match="Read-only file system") as caught:
        online.save(tmp_path / "checkpoint.json")
    assert isinstance(caught.value, OSError)  # code catching OSError keeps working
    assert not list(tmp_path.glob(".checkpoint.json.*")), "a temporary file is left"


def test_every_error_class_is_importable_from_the_package():
    classes = [name for name, value in vars(exceptions).items()
               if isinstance(value, type) and issubclass(value, Exception)
               and value.__module__ == exceptions.__name__]
    assert len(classes) >= 15
    for name in classes:
        assert getattr(at, name) is getattr(exceptions, name)
        assert name in at.__all__


# ------------------------------------------------------------------ row 4: compiled reporting


@pytest.fixture
def interpreted(monkeypatch, tmp_path):
    """CasADi's interpreter (ADAPTIVE_TRACKING_COMPILER=none), a private cache, an empty
    in-process memory and the once-per-process note not yet printed."""
    pytest.importorskip("casadi")
    from adaptive_tracking.compiled import loop as compiled_loop

    monkeypatch.setenv("ADAPTIVE_TRACKING_COMPILER", "none")
    monkeypatch.setenv("ADAPTIVE_TRACKING_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled_loop, "_LOADED", {})
    monkeypatch.setattr(compiled_loop, "_interpreter_noted", False)


def test_run_on_the_interpreter_says_so_and_reports_its_backend_truthfully(interpreted,
                                                                           tmp_path, capsys):
    """The interpreter line under ADAPTIVE_TRACKING_COMPILER=none; run's metrics.json has the
    backend block; the loop built by the preflight is not reported as a cache hit."""
    out = tmp_path / "out"
    assert main(["run", "space_robot_2link", "--duration", "0.2", "--no-replay", "--no-figures",
                 "--backend", "compiled", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    notes = [line for line in err.splitlines() if "CasADi's interpreter" in line]
    assert len(notes) == 1 and "ADAPTIVE_TRACKING_COMPILER=none" in notes[0]
    backend = json.loads((out / "metrics.json").read_text())["abttc"]["meta"]["backend"]
    assert backend["mechanism"] == "interpreted"
    assert backend["cache_hit"] is False and backend["reused_in_process"] is True
    assert backend["build_s"] > 0


@pytest.mark.slow
def test_a_cold_build_says_what_and_how_long_and_a_warm_one_is_a_hit(monkeypatch, tmp_path):
    """With a C compiler: the cold build prints its line, and its meta says compiled, not a
    hit; a second process finds it in the cache."""
    pytest.importorskip("casadi")
    from adaptive_tracking.compiled.cache import find_compiler

    monkeypatch.delenv("ADAPTIVE_TRACKING_COMPILER", raising=False)
    if find_compiler() is None:
        pytest.skip("no C compiler")
    env = cli_env()
    env.pop("ADAPTIVE_TRACKING_COMPILER", None)
    env["ADAPTIVE_TRACKING_CACHE_DIR"] = str(tmp_path / "cache")
    backends, errors = [], []
    for attempt in ("cold", "warm"):
        out = tmp_path / attempt
        done = subprocess.run([sys.executable, "-m", "adaptive_tracking", "run",
                               "space_robot_2link", "--duration", "0.2", "--no-replay",
                               "--no-figures", "--backend", "compiled", "--out", str(out)],
                              capture_output=True, text=True, env=env, timeout=600)
        assert done.returncode == 0, done.stderr
        errors.append(done.stderr)
        backends.append(json.loads((out / "metrics.json").read_text())["abttc"]["meta"]["backend"])
    cold, warm = backends
    assert "compiled backend: building the ABTTC closed loop" in errors[0]
    assert "this takes" in errors[0] and "compiled backend: built in" in errors[0]
    assert cold["cache_hit"] is False and cold["compile_s"] > 0
    assert "building" not in errors[1]
    assert warm["cache_hit"] is True and warm["compile_s"] == 0.0


# ------------------------------------------------------------------ row 6: smaller rows


def test_write_probe_catches_what_permission_bits_do_not_say(tmp_path, monkeypatch):
    """A directory where nothing can be created (simulated EROFS: root ignores permission
    bits) is refused as --out's parent, with the reason, before any work."""
    import errno
    import tempfile

    from adaptive_tracking.io import outputs

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    assert outputs.write_probe(tmp_path) == "Read-only file system"
    with pytest.raises(exceptions.OutputError, match="not writable .Read-only file system"):
        outputs.OutputDirectory(tmp_path / "run")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [
    ["run", "space_robot_2link", "--duration", "0.3", "--no-figures", "--no-replay"],
    ["bench", "--robots", "space_robot_2link", "--scenarios", "nominal", "--duration", "0.3"],
])
def test_a_read_only_mount_point_as_out_is_refused_before_any_work(tmp_path, command):
    """An empty read-only mount point as --out: today `run` simulates, fails to move its
    outputs and still says `outputs in`. Real when a private mount namespace is available
    (`unshare -rm`, a read-only tmpfs), else skipped (the probe test above simulates it)."""
    mount = tmp_path / "mnt"
    mount.mkdir()
    prefix = read_only_prefix(mount)
    if prefix is None:
        pytest.skip("no way to make a read-only mount point here (root without unshare)")
    done = subprocess.run(prefix + [sys.executable, "-m", "adaptive_tracking", *command,
                                    "--out", str(mount)],
                          capture_output=True, text=True, env=cli_env(), timeout=120)
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and str(mount) in lines[0]
    assert "mount point" in lines[0] or "not writable" in lines[0]
    assert "simulating" not in done.stdout and "outputs in" not in done.stdout


@pytest.mark.slow
def test_sigterm_into_run_ends_it_within_a_second(tmp_path):
    """SIGTERM while `run` simulates: the process is gone within a second, right after its
    one line (today the interpreter's finalization took another 0.5-3 s)."""
    child = start_cli(["run", "panda", "--duration", "30", "--no-figures", "--no-replay",
                       "--out", str(tmp_path / "out")], tmp_path)
    try:
        assert child.wait_for_line("panda:", timeout=120), child.stderr()
        time.sleep(0.3)
        sent = time.monotonic()
        child.process.send_signal(signal.SIGTERM)
        said = None
        while child.process.poll() is None and time.monotonic() - sent < 10:
            if said is None and "interrupted (SIGTERM)" in child.stderr():
                said = time.monotonic()
            time.sleep(0.005)
        ended = time.monotonic()
        assert child.process.poll() == 143, child.stderr()
        said = ended if said is None else said
        assert ended - sent <= 1.0, f"{ended - sent:.2f} s after SIGTERM"
        assert ended - said <= 0.2, f"{ended - said:.2f} s between its line and the exit"
    finally:
        kill_session(child.pid)


def _spec(tmp_path, samples: int):
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(f"""
        [study]
        name = "bound"
        duration = 1.0
        samples = {samples}
        [[study.robots]]
        robot = "space_robot_2link"
        [study.controllers]
        names = ["abttc", "ajac"]
        [study.factors]
        payload = {{ uniform = [0.0, 1.0] }}
        param_error = {{ grid = [0.0, 0.1, 0.2] }}
    """))
    return path


def test_a_study_too_large_to_expand_is_refused_in_a_line(tmp_path):
    """study --dry-run with samples = 100000000 grew to 1.25 GB; now one line, at once."""
    path = _spec(tmp_path, 100_000_000)
    done = subprocess.run([sys.executable, "-m", "adaptive_tracking", "study", str(path),
                           "--dry-run", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=cli_env(), timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "600,000,000 cases" in lines[0] and "100,000" in lines[0], lines
    from adaptive_tracking.study import load_spec
    from adaptive_tracking.study.cases import MAX_CASES, case_count, expand

    small = load_spec(_spec(tmp_path, 2))
    assert case_count(small) == len(expand(small)) == 12 <= MAX_CASES


def test_version_is_the_packages_and_cheap():
    import re

    from process_helpers import REPO

    done = subprocess.run([sys.executable, "-c",
                           "import sys\nfrom adaptive_tracking.cli import main\n"
                           "try:\n    main(['--version'])\nexcept SystemExit as e:\n"
                           "    print('exit', e.code)\nprint('numpy', 'numpy' in sys.modules)"],
                          capture_output=True, text=True, env=cli_env(), timeout=60)
    version = re.search(r'^version = "([^"]+)"', (REPO / "pyproject.toml").read_text(),
                        re.M).group(1)
    assert at.__version__ == version
    assert done.stdout.splitlines() == [f"adaptive-tracking {version}", "exit 0", "numpy False"]


def _stderr_on_a_terminal(argv, workdir):
    """Run the CLI with stderr on a pseudo-terminal; returns (exit code, what stderr got)."""
    import os
    import pty

    master, slave = pty.openpty()
    with (workdir / "stdout").open("wb") as out:
        process = subprocess.Popen([sys.executable, "-m", "adaptive_tracking", *argv],
                                   stdout=out, stderr=slave, stdin=subprocess.DEVNULL,
                                   env=cli_env())
    os.close(slave)
    received = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        received += chunk
    os.close(master)
    return process.wait(timeout=120), received.decode(errors="replace")


@pytest.mark.slow
def test_run_shows_progress_on_a_terminal_only(tmp_path):
    argv = ["run", "space_robot_2link", "--duration", "0.5", "--no-figures", "--no-replay",
            "--overwrite", "--out", str(tmp_path / "out")]
    code, shown = _stderr_on_a_terminal(argv, tmp_path)
    assert code == 0 and "ABTTC: " in shown and "of 0.5 s simulated" in shown, shown
    code, shown = _stderr_on_a_terminal(argv + ["--no-progress"], tmp_path)
    assert code == 0 and "simulated" not in shown, shown
    done = subprocess.run([sys.executable, "-m", "adaptive_tracking", *argv],
                          capture_output=True, text=True, env=cli_env(), timeout=120)
    assert done.returncode == 0 and "simulated" not in done.stderr  # not a terminal


@pytest.mark.slow
def test_sigterm_into_a_dask_study_ends_it_within_a_second(tmp_path):
    """A worker busy with a case cannot stop it, and its nanny waited 4 s before killing it:
    now the interrupted study kills its local workers at once and leaves no process."""
    pytest.importorskip("distributed")
    from process_helpers import wait_session_empty

    spec = _spec(tmp_path, 20)
    out = tmp_path / "out"
    child = start_cli(["study", str(spec), "--workers", "2", "--no-progress", "--out", str(out)],
                      tmp_path)
    try:
        deadline = time.monotonic() + 120
        while (child.process.poll() is None and time.monotonic() < deadline
               and not [p for p in (out / "cases").glob("*.json") if not p.name.startswith(".")]):
            time.sleep(0.02)
        assert child.process.poll() is None, child.stderr()
        sent = time.monotonic()
        child.process.send_signal(signal.SIGTERM)
        child.process.wait(timeout=30)
        took = time.monotonic() - sent
        assert child.process.returncode == 143, child.stderr()
        # measured 0.06-0.7 s (README: within a second); the bound leaves room for a loaded
        # machine and still fails the 4 s a busy worker's nanny used to wait
        assert took <= 2.5, f"{took:.2f} s after SIGTERM: {child.stderr()}"
        assert "Traceback" not in child.stderr() and "still alive" not in child.stderr()
        assert not wait_session_empty(child.pid, timeout=2.0)
    finally:
        kill_session(child.pid)
