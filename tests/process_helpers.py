"""Helpers for tests that drive the CLI in a real process and interrupt it: start it as a
terminal would (SIGINT not ignored, its own session so the test can signal its process group
and find every process it left), wait for a line, signal, and list what survived via /proc."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def cli_env() -> dict:
    """The environment for `python -m adaptive_tracking` run from this checkout."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _reset_sigint() -> None:
    # A background job of a non-interactive shell (CI) inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler: reset it, as a terminal's foreground job has it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@dataclass
class Child:
    """A CLI process in its own session, its stdout and stderr going to files."""

    process: subprocess.Popen
    stdout_path: Path
    stderr_path: Path

    @property
    def pid(self) -> int:
        return self.process.pid

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def wait_for_line(self, prefix: str, timeout: float) -> bool:
        """True once stdout has a line starting with `prefix`; False if the process ended or
        `timeout` passed first."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(line.startswith(prefix) for line in self.stdout().splitlines()):
                return True
            if self.process.poll() is not None:
                return False
            time.sleep(0.02)
        return False


def start_cli(argv: list[str], workdir: Path, env: dict | None = None, name: str = "cli") -> Child:
    """Start `python -m adaptive_tracking ARGV` in a new session with SIGINT at its default."""
    stdout_path = workdir / f"{name}.stdout"
    stderr_path = workdir / f"{name}.stderr"
    with stdout_path.open("wb") as out, stderr_path.open("wb") as err:
        process = subprocess.Popen([sys.executable, "-m", "adaptive_tracking", *argv],
                                   env=env or cli_env(), stdout=out, stderr=err,
                                   stdin=subprocess.DEVNULL, start_new_session=True,
                                   preexec_fn=_reset_sigint)
    return Child(process, stdout_path, stderr_path)


def session_processes(session_id: int) -> list[tuple[int, str, str]]:
    """(pid, state, command name) of every live (non-zombie) process in a session."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            text = (entry / "stat").read_text()
        except OSError:
            continue  # it ended meanwhile
        name = text[text.index("(") + 1:text.rindex(")")]
        fields = text[text.rindex(")") + 2:].split()
        state, session = fields[0], int(fields[3])
        if session == session_id and state != "Z":
            found.append((int(entry.name), state, name))
    return found


def kill_session(session_id: int) -> None:
    """SIGKILL whatever is left in a session (a test's clean-up after a failure)."""
    for pid, _, _ in session_processes(session_id):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def wait_exit(child: Child, timeout: float) -> float | None:
    """Seconds until the child exited, or None if it was still running after `timeout`."""
    start = time.monotonic()
    try:
        child.process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    return time.monotonic() - start


def wait_session_empty(session_id: int, timeout: float) -> list[tuple[int, str, str]]:
    """Wait until no process of the session is left; returns those still there at `timeout`."""
    deadline = time.monotonic() + timeout
    while True:
        left = session_processes(session_id)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


def read_only_prefix(directory: Path) -> list[str] | None:
    """argv prefix under which `directory` is read-only for the command that follows, or None.

    A normal user gets chmod 555 (and an empty prefix). Root ignores permission bits, so for root
    an empty read-only tmpfs is mounted over `directory` inside a private user + mount
    namespace (`unshare -rm`): a real read-only file system (EROFS) that only the child sees.
    None when neither works here."""
    if os.geteuid() != 0:
        directory.chmod(0o555)
        return []
    if shutil.which("unshare") is None:
        return None
    prefix = ["unshare", "-rm", "sh", "-c",
              'mount -t tmpfs -o ro,size=16k tmpfs "$0" && exec "$@"', str(directory)]
    probe = subprocess.run(prefix + [sys.executable, "-c",
                                     f"import os; os.mkdir({str(directory / 'x')!r})"],
                           capture_output=True, text=True, timeout=30)
    if "Read-only file system" not in probe.stderr:
        return None
    return prefix
