"""`adaptive_tracking.io.outputs`: files written atomically, output directories that are whole or
absent (refusals that create nothing, a lock against a second writer, overwrite that replaces
whole, a failed or interrupted run kept beside the target), and signals as exceptions.

Each test is a row of issue 11's table at the level of the module: today `run`, `paper` and
`bench` write straight into --out (mkdir + write_text), which mixes runs, crashes with
NotADirectoryError / EROFS tracebacks and leaves an empty folder after a refusal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from process_helpers import cli_env, read_only_prefix

from adaptive_tracking.exceptions import AdaptiveTrackingError, OutputError
from adaptive_tracking.io.outputs import (
    Interrupted,
    OutputDirectory,
    OutputLock,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    check_target,
    deferred_signals,
    forget_caught_interrupt,
    interrupt_exit_code,
    sigterm_as_interrupt,
)


def tree(root: Path) -> list[str]:
    """Every path under root (hidden ones included), relative, sorted."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def old_run(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "metrics.json").write_text('{"abttc": {}}\n')
    (path / "log_abttc.npz").write_bytes(b"old log")
    (path / "replay.html").write_text("old replay")
    return path


# --------------------------------------------------------------------------- files


def test_atomic_write_replaces_whole_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "metrics.json"
    atomic_write_text(target, "old\n")
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"
    atomic_write_bytes(tmp_path / "data.bin", b"\x00\x01")
    assert (tmp_path / "data.bin").read_bytes() == b"\x00\x01"
    assert tree(tmp_path) == ["data.bin", "metrics.json"]


def test_a_writer_interrupted_midway_leaves_the_old_file(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text('{"complete": true}\n')
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as temporary:
            with temporary.open("w") as handle:
                handle.write('{"comple')  # half a file when Ctrl-C lands
                handle.flush()
                raise KeyboardInterrupt
    assert target.read_text() == '{"complete": true}\n'
    assert tree(tmp_path) == ["metrics.json"]


def test_atomic_path_keeps_the_suffix_for_numpy_and_matplotlib(tmp_path):
    # np.savez appends ".npz" to a name without it; savefig picks the format from the suffix.
    target = tmp_path / "log_abttc.npz"
    with atomic_path(target) as temporary:
        assert temporary.parent == tmp_path and temporary.suffix == ".npz"
        assert temporary.name.startswith(".")  # hidden from the run browser meanwhile
        np.savez_compressed(temporary, t=np.arange(3.0))
    with np.load(target) as log:
        assert log["t"].tolist() == [0.0, 1.0, 2.0]
    assert tree(tmp_path) == ["log_abttc.npz"]


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("case", ["file", "under_file", "non_empty", "broken_link"])
def test_bad_targets_are_refused_in_one_line_creating_nothing(tmp_path, case):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a directory")
    targets = {"file": a_file, "under_file": a_file / "sub" / "run",
               "non_empty": old_run(tmp_path / "run"), "broken_link": tmp_path / "link"}
    if case == "broken_link":
        targets["broken_link"].symlink_to(tmp_path / "gone")
    expected = {"file": "is a file, not a directory", "under_file": "is a file, so no directory",
                "non_empty": "use --overwrite to replace it", "broken_link": "broken symbolic"}
    before = tree(tmp_path)
    with pytest.raises(OutputError) as refused:
        OutputDirectory(targets[case])
    message = str(refused.value)
    assert expected[case] in message and str(targets[case]) in message
    assert "\n" not in message and isinstance(refused.value, AdaptiveTrackingError)
    assert tree(tmp_path) == before


def test_an_empty_directory_and_overwrite_are_accepted(tmp_path):
    (tmp_path / "empty").mkdir()
    check_target(tmp_path / "empty")
    check_target(old_run(tmp_path / "run"), overwrite=True)
    check_target(tmp_path / "new" / "deeper")


def test_overwrite_never_replaces_the_current_directory(tmp_path, monkeypatch):
    work = old_run(tmp_path / "work")
    monkeypatch.chdir(work)
    with pytest.raises(OutputError, match="will not replace it"):
        OutputDirectory(Path("."), overwrite=True)
    with pytest.raises(OutputError, match="will not replace it"):
        OutputDirectory(Path(".."), overwrite=True)


def test_unwritable_parent_is_refused_before_any_work(tmp_path, monkeypatch):
    """The logic, everywhere (root included): os.access says the ancestor is not writable."""
    parent = tmp_path / "ro"
    parent.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == parent
                        else real_access(path, mode))
    with pytest.raises(OutputError, match=r"is not writable \(read-only\?\)"):
        OutputDirectory(parent / "run")
    with pytest.raises(OutputError, match="not writable"):
        OutputDirectory(parent / "a" / "b")
    assert tree(tmp_path) == ["ro"]


def test_read_only_file_system_is_refused_for_real(tmp_path):
    """A really read-only directory: chmod 555 for a normal user; for root (which ignores
    permission bits) an empty read-only tmpfs in a private user + mount namespace."""
    read_only = tmp_path / "ro"
    read_only.mkdir()
    prefix = read_only_prefix(read_only)
    if prefix is None:
        pytest.skip("no way to make a read-only directory here (root without unshare)")
    script = textwrap.dedent(f"""
        from adaptive_tracking.exceptions import OutputError
        from adaptive_tracking.io.outputs import OutputDirectory
        for target in ({str(read_only / 'run')!r}, {str(read_only / 'a' / 'b')!r}):
            try:
                OutputDirectory(target)
            except OutputError as error:
                print("refused:", error)
            else:
                print("accepted", target)
    """)
    completed = subprocess.run(prefix + [sys.executable, "-c", script], capture_output=True,
                               text=True, timeout=60, env=cli_env())
    lines = completed.stdout.splitlines()
    assert completed.returncode == 0, completed.stderr
    assert len(lines) == 2 and all(line.startswith("refused:") and "not writable" in line
                                   for line in lines), completed.stdout
    read_only.chmod(0o755)
    assert tree(tmp_path) == ["ro"]


# --------------------------------------------------------------------------- transaction


def test_success_puts_the_directory_in_place_and_nothing_else(tmp_path):
    target = tmp_path / "runs" / "panda"
    with OutputDirectory(target) as directory:
        assert directory.path != target and directory.path.parent == target.parent
        assert not target.exists()  # nothing visible at --out while the run works
        atomic_write_text(directory.path / "metrics.json", "{}\n")
        (directory.path / "log_abttc.npz").write_bytes(b"log")
    assert directory.committed and directory.path == target and directory.kept is None
    assert tree(tmp_path) == ["runs", "runs/panda", "runs/panda/log_abttc.npz",
                              "runs/panda/metrics.json"]


def test_overwrite_replaces_the_old_run_whole(tmp_path):
    target = old_run(tmp_path / "run")
    with OutputDirectory(target, overwrite=True) as directory:
        atomic_write_text(directory.path / "metrics.json", '{"ajac": {}}\n')
        # The old run stays whole until the new one is complete.
        assert sorted(p.name for p in target.iterdir()) == ["log_abttc.npz", "metrics.json",
                                                            "replay.html"]
    assert sorted(p.name for p in target.iterdir()) == ["metrics.json"]  # no stale ABTTC files
    assert (target / "metrics.json").read_text() == '{"ajac": {}}\n'
    assert tree(tmp_path) == ["run", "run/metrics.json"]


@pytest.mark.parametrize("failure", [KeyboardInterrupt, RuntimeError, "sigterm"])
def test_a_failed_run_keeps_what_it_computed_beside_an_untouched_target(tmp_path, failure,
                                                                         capsys):
    target = old_run(tmp_path / "run")
    directory = OutputDirectory(target, overwrite=True)
    error = Interrupted(signal.SIGTERM) if failure == "sigterm" else failure("boom")
    with pytest.raises(type(error)):
        with directory:
            atomic_write_text(directory.path / "metrics.json", '{"ajac": {}}\n')
            raise error
    kept = tmp_path / "run.incomplete"
    assert directory.kept == kept and not directory.committed
    assert (kept / "metrics.json").read_text() == '{"ajac": {}}\n'
    assert (target / "replay.html").read_text() == "old replay"  # the old run, whole
    reason = "error (RuntimeError)" if failure is RuntimeError else "interrupt"
    assert directory.message == (f"kept what was computed before the {reason} in {kept} "
                                 f"({target} is unchanged)")
    assert capsys.readouterr().err.strip() == directory.message  # one line, on stderr
    assert tree(tmp_path) == ["run", "run.incomplete", "run.incomplete/metrics.json",
                              "run/log_abttc.npz", "run/metrics.json", "run/replay.html"]


def test_an_empty_current_directory_as_target_stays_the_same_directory(tmp_path,
                                                                       monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    inode = work.stat().st_ino
    with OutputDirectory(Path(".")) as directory:
        (directory.path / "metrics.json").write_text("{}")
    # The shell sitting in it still sees the outputs (the same directory, not a new one).
    assert work.stat().st_ino == inode and Path.cwd() == work
    assert tree(tmp_path) == ["work", "work/metrics.json"]


def test_a_newer_failure_replaces_the_older_incomplete_and_success_removes_it(tmp_path):
    target = tmp_path / "run"
    for attempt in ("first", "second"):
        with pytest.raises(RuntimeError):
            with OutputDirectory(target, echo=None) as directory:
                (directory.path / f"{attempt}.txt").write_text(attempt)
                raise RuntimeError
    assert tree(tmp_path) == ["run.incomplete", "run.incomplete/second.txt"]
    with OutputDirectory(target) as directory:
        (directory.path / "metrics.json").write_text("{}")
    assert tree(tmp_path) == ["run", "run/metrics.json"]


def test_a_refusal_inside_the_block_leaves_no_folder_at_all(tmp_path):
    """e.g. an unreachable trajectory refused after the directory was opened: nothing was
    computed, so neither the target, nor a staging or .incomplete folder, nor the parents."""
    from adaptive_tracking.exceptions import TrajectoryError

    with pytest.raises(TrajectoryError):
        with OutputDirectory(tmp_path / "new" / "deeper" / "run"):
            raise TrajectoryError("the path leaves the workspace at t = 1.2 s")
    assert tree(tmp_path) == []


def test_a_second_writer_is_refused_in_one_line(tmp_path):
    target = tmp_path / "run"
    with OutputDirectory(target) as first:
        (first.path / "metrics.json").write_text("{}")
        # Refused by the checks before any work, and by the lock itself (a writer that
        # passed the checks just before the first one took the lock).
        with pytest.raises(OutputError) as refused:
            OutputDirectory(target, overwrite=True)
        assert f"is being written by another adaptive-tracking process (pid {os.getpid()})" \
            in str(refused.value)
        with pytest.raises(OutputError, match="is being written by another"):
            OutputLock(target).acquire()
    assert tree(tmp_path) == ["run", "run/metrics.json"]  # the first run, alone


def test_a_second_writer_in_another_process_is_refused(tmp_path):
    target = tmp_path / "run"
    script = textwrap.dedent(f"""
        from adaptive_tracking.io.outputs import OutputDirectory
        from adaptive_tracking.exceptions import OutputError
        try:
            with OutputDirectory({str(target)!r}) as directory:
                (directory.path / "other.json").write_text("{{}}")
        except OutputError as error:
            print(error)
    """)
    with OutputLock(target):
        completed = subprocess.run([sys.executable, "-c", script], capture_output=True,
                                   text=True, timeout=60, env=cli_env())
    assert "is being written by another adaptive-tracking process" in completed.stdout
    assert not target.exists() and tree(tmp_path) == []


def test_the_lock_is_released_on_every_exit(tmp_path):
    target = tmp_path / "run"
    with pytest.raises(RuntimeError):
        with OutputDirectory(target, echo=None):
            raise RuntimeError
    with OutputLock(target) as lock:  # free again
        assert lock.held and lock.path == tmp_path / ".run.lock"
    assert not lock.path.exists()


def test_leftovers_of_a_killed_writer_are_recovered(tmp_path):
    """SIGKILL between the two renames of an overwrite leaves the old run at .run.old-PID and
    no target; the next writer puts it back before it starts, and drops stale staging."""
    old_run(tmp_path / ".run.old-99999")
    (tmp_path / ".run.partial-99998").mkdir()
    directory = OutputDirectory(tmp_path / "run", overwrite=True)
    with pytest.raises(RuntimeError):
        with directory:
            assert (tmp_path / "run" / "replay.html").read_text() == "old replay"
            raise RuntimeError  # nothing written: the recovered run stays as it was
    assert tree(tmp_path) == ["run", "run/log_abttc.npz", "run/metrics.json", "run/replay.html"]


# --------------------------------------------------------------------------- signals


def test_sigterm_becomes_an_interrupt_with_exit_code_143():
    with pytest.raises(Interrupted) as raised:
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
    assert isinstance(raised.value, KeyboardInterrupt)
    assert interrupt_exit_code(raised.value) == 143
    assert interrupt_exit_code(KeyboardInterrupt()) == 130
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_deferred_signals_hold_an_interrupt_until_the_critical_part_is_done():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            signal.raise_signal(signal.SIGINT)
            done.append("renamed")  # not cut short
    assert done == ["renamed"]
    with deferred_signals(reraise=False):
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_caught_interrupt_does_not_turn_into_death_by_sigint(tmp_path):
    """CPython under `python -m` dies by SIGINT after a KeyboardInterrupt that ended a string
    exec (dataclasses, namedtuple: any import) even when it was caught;
    forget_caught_interrupt() makes the returned exit code stand."""
    package = tmp_path / "probe"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "__main__.py").write_text(textwrap.dedent("""
        import sys
        from adaptive_tracking.io.outputs import forget_caught_interrupt
        try:
            exec("raise KeyboardInterrupt")
        except KeyboardInterrupt:
            if sys.argv[1] == "forget":
                forget_caught_interrupt()
        sys.exit(130)
    """))
    env = cli_env()
    env["PYTHONPATH"] = f"{tmp_path}{os.pathsep}{env['PYTHONPATH']}"
    codes = {how: subprocess.run([sys.executable, "-m", "probe", how], env=env,
                                 timeout=60).returncode for how in ("keep", "forget")}
    assert codes == {"keep": -signal.SIGINT, "forget": 130}
    forget_caught_interrupt()  # harmless in-process
