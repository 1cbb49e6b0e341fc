"""Synthetic runs for the visualization and server tests: a joint-space sinusoid on a
registered robot, its task positions by Pinocchio forward kinematics of the loaded model, and
a fixture run folder (metrics.json, replay.html, a PNG), and `serving`, a run browser that is
stopped whatever the test does. No simulator involved."""

from __future__ import annotations

import contextlib
import json
import threading
import zlib
from pathlib import Path

import numpy as np

from adaptive_tracking.model import robots

# Rest postures away from joint limits; amplitude (rad) and frequency (Hz) of the motion.
REST = {
    "panda": np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]),
    "space_robot_2link": np.array([0.0, np.pi / 3, -2 * np.pi / 3]),
}


def joint_motion(name: str, t: np.ndarray, amplitude: float = 0.3, frequency: float = 0.5):
    """q(t) (T, n) = rest + amplitude * sin(2 pi f t + phase_j) * weight_j."""
    rest = REST[name]
    n = rest.size
    phase = np.linspace(0.0, np.pi / 2, n)
    weight = np.linspace(1.0, 0.5, n)
    return rest + amplitude * weight * np.sin(2 * np.pi * frequency * np.asarray(t)[:, None] + phase)


def task_positions(loaded, q: np.ndarray) -> np.ndarray:
    """x (T, m) of the loaded robot's task frame for configurations (T, n)."""
    import pinocchio as pin

    data = loaded.model.createData()
    out = np.empty((len(q), loaded.m))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(loaded.model, data, qk)
        out[k] = data.oMf[loaded.frame_id].translation[loaded.task_rows]
    return out


def synthetic_run(name: str, label: str, duration: float = 3.0, dt: float = 1e-3,
                  amplitude: float = 0.3, frequency: float = 0.5):
    """A ReplayRun of `duration` s sampled every `dt` s (x_d: x shifted by 5 mm on axis 0)."""
    from adaptive_tracking.viz.replay import ReplayRun

    loaded = robots.load(name)
    t = np.linspace(0.0, duration, int(round(duration / dt)) + 1)
    q = joint_motion(name, t, amplitude, frequency)
    x = task_positions(loaded, q)
    x_d = x.copy()
    x_d[:, 0] += 0.005
    return ReplayRun(label=label, robot=loaded.spec, t=t, q=q, x=x, x_d=x_d)


def tiny_png(width: int = 4, height: int = 3) -> bytes:
    """A valid RGB PNG (a gradient) written with zlib only."""
    import struct

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    rows = b"".join(
        b"\x00" + b"".join(bytes((x * 60 % 256, y * 80 % 256, 128)) for x in range(width))
        for y in range(height))
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


PAPER_LIKE_METRICS = {
    "abttc": {"settle_time_1cm": 4.2, "settle_time_1mm": 6.3, "rms_error_tail": 0.00021,
              "max_error_tail": 0.0004, "max_torque": 31.5, "diverged": False,
              "diverged_at": None, "wall_time_s": 2.4},
    "ajac": {"settle_time_1cm": 28.7, "settle_time_1mm": None, "rms_error_tail": 0.0123,
             "max_error_tail": 0.03, "max_torque": 88.0, "diverged": True,
             "diverged_at": 33.1, "wall_time_s": 1.9},
}


def write_run_folder(folder: Path, replay_runs=None, metrics=None) -> Path:
    """metrics.json, path.png and (if replay_runs) replay.html in `folder`."""
    from adaptive_tracking.viz.replay import write_replay

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(json.dumps(metrics or PAPER_LIKE_METRICS))
    (folder / "path.png").write_bytes(tiny_png())
    if replay_runs:
        write_replay(folder / "replay.html", replay_runs, fps=30)
    return folder


@contextlib.contextmanager
def serving(directory, **options):
    """A run browser on 127.0.0.1, port 0, stopped (threads and all) whatever the test does."""
    from adaptive_tracking.viz.server import start_server

    server, thread = start_server(directory, port=0, **options)
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
        assert not thread.is_alive()
        prefix = getattr(server, "thread_name_prefix", None)
        if prefix:  # no worker left behind
            assert not [t for t in threading.enumerate() if t.name.startswith(prefix)]
