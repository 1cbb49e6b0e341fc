"""Live view: stream a simulation to a meshcat viewer on loopback while it runs.

    with LiveView(spec) as view:              # starts the server, prints the URL
        simulate(..., observer=view.observer) # robot pose and traced path, throttled

`LiveView` starts its own meshcat server process (`viz.meshcat_server`: HTTP and ZMQ bound to
127.0.0.1 only) in a new session and stops it, with its whole process group, however the
block ends: normal exit, exception, Ctrl-C, or SIGTERM (a handler turns SIGTERM into
SystemExit while the view is open). meshcat's own `Visualizer.close()` is broken in 0.3.2 and
its server would otherwise outlive a killed parent; ours also exits when its parent dies.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import AdaptiveTrackingError
from adaptive_tracking.model.robots import RobotSpec
from adaptive_tracking.viz import scene

MAX_TRACE_POINTS = 2000


class LiveViewError(AdaptiveTrackingError):
    """The live viewer's meshcat server could not start."""


class LiveView:
    """A meshcat viewer of one robot, fed by `observer(t, q, x, x_d)`.

    robot: the spec being simulated (the space robot is drawn as its floating robot).
    desired_path: optional (K, m) desired task positions (m) drawn once in green; without it
        the desired points seen by the observer are drawn as they come.
    rate_hz: at most this many pose updates per wall-clock second.
    realtime: if set, slow the simulation down to `realtime` x wall-clock speed (1.0 = real
        time) so the motion can be watched; None lets it run as fast as it can.
    out: where the URL line is printed (default: sys.stdout at that time); quiet: print nothing.
    """

    def __init__(self, robot: RobotSpec, desired_path: np.ndarray | None = None,
                 rate_hz: float = 30.0, realtime: float | None = None,
                 mesh_resolution: float | None = scene.DEFAULT_MESH_RESOLUTION,
                 out=None, quiet: bool = False, startup_timeout: float = 30.0) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        if realtime is not None and realtime <= 0:
            raise ValueError(f"realtime must be positive, got {realtime}")
        self.spec = robot
        self.desired_path = desired_path
        self.min_interval = 1.0 / rate_hz
        self.realtime = realtime
        self.mesh_resolution = mesh_resolution
        self.out = out
        self.quiet = quiet
        self.startup_timeout = startup_timeout
        self.server_proc: subprocess.Popen | None = None
        self.url: str | None = None
        self.zmq_url: str | None = None
        self.vis = None
        self.updates = 0
        self._robot: scene.DisplayRobot | None = None
        self._nodes: dict[int, object] = {}
        self._log_file = None
        self._previous_sigterm = None
        self._trace: list[np.ndarray] = []
        self._desired: list[np.ndarray] = []
        self._last_update = -np.inf
        self._last_line = -np.inf
        self._clock_start: tuple[float, float] | None = None
        self._alive = False
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> "LiveView":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        """Start the server, draw the robot and print the URL."""
        self._robot = scene.display_robot(self.spec)
        self._start_server()
        self._install_sigterm_handler()
        atexit.register(self.stop)
        import zmq

        meshcat = scene.import_meshcat()

        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
            self.vis = meshcat.Visualizer(zmq_url=self.zmq_url)
        socket = self.vis.window.zmq_socket
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.RCVTIMEO, 10000)  # a dead server must not hang the simulation
        socket.setsockopt(zmq.SNDTIMEO, 10000)
        self._alive = True
        root = self.vis["live"]
        self._nodes = scene.draw_robot(root["robot"], self._robot, resolution=self.mesh_resolution)
        self._set_pose(self._rest_configuration())
        if not any(self.spec.gravity):  # in orbit: no floor
            self.vis["/Grid"].set_property("visible", False)
        if scene.is_planar_top_view(self.spec):  # planar task: look from above (y-up frame)
            self.vis["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 6.0, 1.5])
        if self.desired_path is not None:
            desired = scene.task_points_3d(self._robot, self.spec, self.desired_path)
            scene.draw_line(root["desired_path"], desired, scene.DESIRED_COLOR)
        if not self.quiet:
            print(f"live view: open {self.url} (meshcat on 127.0.0.1, stops with the command)",
                  file=self.out or sys.stdout, flush=True)

    def _rest_configuration(self) -> np.ndarray:
        import pinocchio as pin

        if self._robot.floating:
            return np.zeros(3)  # the equivalent arm's q (base attitude, q1, q2)
        return pin.neutral(self._robot.model)

    def _start_server(self) -> None:
        self._log_file = tempfile.NamedTemporaryFile(prefix="meshcat-live-", suffix=".log",
                                                     delete=False)
        command = [sys.executable, "-u", "-m", "adaptive_tracking.viz.meshcat_server",
                   "--parent-pid", str(os.getpid())]
        self.server_proc = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=self._log_file, stderr=subprocess.STDOUT,
            start_new_session=True)
        deadline = time.monotonic() + self.startup_timeout
        text = ""
        while time.monotonic() < deadline:
            text = Path(self._log_file.name).read_text(errors="replace")
            zmq_match = re.search(r"^zmq_url=(\S+)$", text, re.M)
            web_match = re.search(r"^web_url=(\S+)$", text, re.M)
            if zmq_match and web_match:
                self.zmq_url, self.url = zmq_match.group(1), web_match.group(1)
                return
            if self.server_proc.poll() is not None:
                break
            time.sleep(0.05)
        last = text.strip().splitlines()[-1] if text.strip() else "no output"
        raise LiveViewError(f"the meshcat server did not start ({last})")

    def _install_sigterm_handler(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return

        def on_sigterm(signum, frame):
            raise SystemExit(128 + signum)

        self._previous_sigterm = signal.signal(signal.SIGTERM, on_sigterm)

    def stop(self) -> None:
        """Stop the server process group (idempotent)."""
        with self._lock:
            self._alive = False
            if self.vis is not None:
                with contextlib.suppress(Exception):
                    self.vis.window.zmq_socket.close(linger=0)
                self.vis = None
            proc, self.server_proc = self.server_proc, None
            if proc is not None:
                _kill_group(proc)
            if self._previous_sigterm is not None:
                with contextlib.suppress(ValueError):  # not in the main thread any more
                    signal.signal(signal.SIGTERM, self._previous_sigterm)
                self._previous_sigterm = None
            if self._log_file is not None:
                self._log_file.close()
                with contextlib.suppress(OSError):
                    os.unlink(self._log_file.name)
                self._log_file = None
        with contextlib.suppress(Exception):
            atexit.unregister(self.stop)

    @property
    def server_pid(self) -> int | None:
        return None if self.server_proc is None else self.server_proc.pid

    # ------------------------------------------------------------------ updates

    def observer(self, t: float, q, x, x_d) -> None:
        """Record the sample; redraw the pose (at most `rate_hz` per second) and the traced
        path (a few times per second). Units: t in s, q in rad, x and x_d in m (task axes)."""
        if not self._alive:
            return
        now = time.monotonic()
        if self.realtime is not None:
            if self._clock_start is None:
                self._clock_start = (now, float(t))
            ahead = (float(t) - self._clock_start[1]) / self.realtime - (now - self._clock_start[0])
            if ahead > 0:
                time.sleep(ahead)
                now = time.monotonic()
        q = np.asarray(q, dtype=float).reshape(-1)
        fill = None
        if len(self.spec.task_axes) < 3:  # draw planar tasks at the frame's true height
            fill = scene.frame_positions(self._robot, self._robot.configurations(q[None, :]))
        self._trace.append(scene.task_points_3d(self._robot, self.spec, x, fill)[0])
        if self.desired_path is None:
            self._desired.append(scene.task_points_3d(self._robot, self.spec, x_d, fill)[0])
        if now - self._last_update < self.min_interval:
            return
        self._last_update = now
        try:
            self._set_pose(q)
            if now - self._last_line >= 0.25:
                self._last_line = now
                self._draw_paths()
            self.updates += 1
        except Exception as error:  # the viewer is a convenience: never break the simulation
            import zmq

            if isinstance(error, zmq.ZMQError):
                print(f"live view: meshcat server not responding ({error}); view disabled",
                      file=sys.stderr)
                self._alive = False
            else:
                raise

    def _set_pose(self, q: np.ndarray) -> None:
        robot = self._robot
        poses = robot.body_poses(robot.configurations(q[None, :]))[0]
        for b, joint in enumerate(robot.moving_joints):
            self._nodes[joint].set_transform(poses[b])

    def _draw_paths(self) -> None:
        root = self.vis["live"]
        keep = np.unique(np.linspace(0, len(self._trace) - 1,
                                     min(len(self._trace), MAX_TRACE_POINTS)).astype(int))
        scene.draw_line(root["traced_path"], np.asarray(self._trace)[keep], scene.RUN_COLORS[0])
        if self.desired_path is None and self._desired:
            scene.draw_line(root["desired_path"], np.asarray(self._desired)[keep],
                            scene.DESIRED_COLOR)


def live_view_or_none(stack: contextlib.ExitStack, robot: RobotSpec, desired_path=None):
    """A LiveView entered on `stack` (so it stops when the stack closes, however the command
    ends), or None after a one-line warning when it cannot start: a run never needs its viewer."""
    try:
        return stack.enter_context(LiveView(robot, desired_path=desired_path))
    except Exception as error:  # noqa: BLE001 - the simulation goes on without the viewer
        print(f"warning: live view unavailable ({type(error).__name__}: {error})", file=sys.stderr)
        return None


def _kill_group(proc: subprocess.Popen, grace: float = 2.0) -> None:
    """SIGTERM the process group of `proc` (its own session), then SIGKILL if needed."""
    if proc.poll() is not None:
        return
    try:
        group = os.getpgid(proc.pid)
    except ProcessLookupError:
        group = None
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            if group is not None and group == proc.pid:
                os.killpg(group, sig)
            else:
                proc.send_signal(sig)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.wait()
