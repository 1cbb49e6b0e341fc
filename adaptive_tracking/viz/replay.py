"""Replays: a recorded run as ONE self-contained HTML file that opens offline in a browser.

`write_replay(path, runs, fps=30)` draws each run (robot, desired path in green, traced path in
the run's colour, a sphere on the desired point, a text label) and animates the robot in real
time with meshcat's animation format: one clip per moving body (position + quaternion tracks,
float32 arrays, `fps` keyframes per second, padded so all runs share one duration and loop
together). Several runs sit side by side through `ReplayRun.offset` (see `side_by_side`).

The scene is recorded with no meshcat server (`viz.scene.SceneRecorder`). The file holds the
meshcat viewer bundle and the scene commands, each zlib-compressed and base64-encoded inside
`<script type="application/octet-stream">` tags, and a few lines of JavaScript that inflate
them with the browser's `DecompressionStream` and feed the commands to `MeshCat.Viewer`: no
network access, no external script (the format lives in `viz.replay_html`). `read_replay` /
`replay_summary` parse such a file back (tests and tools use them).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.model.robots import RobotSpec
from adaptive_tracking.viz import scene
from adaptive_tracking.viz.replay_html import (
    REPLAY_FORMAT,
    read_replay,
    render_html,
    replay_summary,
)

MAX_PATH_POINTS = 2000  # polyline vertices per path: plenty for a smooth curve, few bytes
_LOOP_REPEAT = 2201  # THREE.LoopRepeat


@dataclass
class ReplayRun:
    """One run to show. Units: t in s, q the logged readable joint coordinates (T, n: rad, m for
    prismatic joints; a continuous joint's angle, not its cos/sin), x and x_d in m on the
    robot's task axes (T, m), offset in m (where this run's world origin is drawn). The drawn
    model locks the joints `robots.load` locks for `robot`, so its joints are the logged ones."""

    label: str
    robot: RobotSpec
    t: np.ndarray
    q: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # pose tasks: the task frame's world rotation (T, 3, 3), drawn as a triad at the task point
    rotation: np.ndarray | None = None


# --------------------------------------------------------------------------- validation


def _checked(run: ReplayRun) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrays of a run cut at the first non-finite row (a diverged run keeps what it had)."""
    t = np.asarray(run.t, dtype=float).reshape(-1)
    q = np.atleast_2d(np.asarray(run.q, dtype=float))
    x = np.atleast_2d(np.asarray(run.x, dtype=float))
    x_d = np.atleast_2d(np.asarray(run.x_d, dtype=float))
    m = len(run.robot.task_axes)
    for name, array in (("q", q), ("x", x), ("x_d", x_d)):
        if len(array) != len(t):
            raise ParameterError(f"replay run {run.label!r}: {name} has {len(array)} rows, t has {len(t)}")
    if x.shape[1] != m or x_d.shape[1] != m:
        raise ParameterError(
            f"replay run {run.label!r}: x and x_d need {m} columns (task axes {run.robot.task_axes!r})"
        )
    finite = np.isfinite(t) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(x), axis=1)
    bad = np.flatnonzero(~finite)
    stop = int(bad[0]) if bad.size else len(t)
    if stop == 0:
        raise ParameterError(f"replay run {run.label!r}: no finite sample to show")
    if np.any(np.diff(t[:stop]) < 0):
        raise ParameterError(f"replay run {run.label!r}: t must be non-decreasing")
    return t[:stop], q[:stop], x[:stop], x_d[:stop]


def _resample(t: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of values (T, k) at times (relative to t[0]); held at the ends."""
    rel = t - t[0]
    return np.column_stack([np.interp(times, rel, values[:, j]) for j in range(values.shape[1])])


def _decimate(count: int, limit: int) -> np.ndarray:
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(int))


# --------------------------------------------------------------------------- layout


def side_by_side(runs: list[ReplayRun], spacing: float | None = None) -> list[ReplayRun]:
    """Copies of `runs` placed next to each other: along world y for 3D tasks (seen from +x),
    along x for planar tasks (seen from above). `spacing` in m; default: 1.6 x the largest
    extent of the runs' paths and body origins
    (bodies reach past their origins), at least 1 m."""
    if spacing is None:
        extents = []
        for run in runs:
            _, q, x, x_d = _checked(run)
            robot = _display_robot(run.robot)
            poses = robot.body_poses(robot.configurations(q[_decimate(len(q), 50)]))
            cloud = np.vstack([poses[:, :, :3, 3].reshape(-1, 3),
                               scene.task_points_3d(robot, run.robot, x),
                               scene.task_points_3d(robot, run.robot, x_d)])
            extents.append(scene.reach_extent(cloud))
        spacing = max(1.0, 1.6 * max(extents, default=1.0))
    placed = []
    for k, run in enumerate(runs):
        shift = (k - (len(runs) - 1) / 2.0) * spacing
        offset = (shift, 0.0, 0.0) if scene.is_planar_top_view(run.robot) else (0.0, shift, 0.0)
        placed.append(replace(run, offset=offset))
    return placed


@lru_cache(maxsize=8)
def _display_robot_cached(spec: RobotSpec) -> scene.DisplayRobot:
    return scene.display_robot(spec)


def _display_robot(spec: RobotSpec) -> scene.DisplayRobot:
    return _display_robot_cached(spec)


# --------------------------------------------------------------------------- writing


def _ext_float32(values: np.ndarray):
    import umsgpack

    return umsgpack.Ext(0x17, np.ascontiguousarray(values, dtype=np.float32).tobytes())


def _clip(fps: int, positions: np.ndarray, quaternions: np.ndarray) -> dict:
    frames = np.arange(len(positions), dtype=np.float32)
    return {
        "fps": fps,
        "name": "default",
        "tracks": [
            {"name": ".position", "type": "vector3", "times": _ext_float32(frames),
             "values": _ext_float32(positions.reshape(-1))},
            {"name": ".quaternion", "type": "quaternion", "times": _ext_float32(frames),
             "values": _ext_float32(quaternions.reshape(-1))},
        ],
    }


def _pad(values: np.ndarray, frames: int) -> np.ndarray:
    if len(values) >= frames:
        return values[:frames]
    return np.concatenate([values, np.repeat(values[-1:], frames - len(values), axis=0)])


def write_replay(path, runs: list[ReplayRun], fps: int = 30, title: str | None = None,
                 mesh_resolution: float | None = scene.DEFAULT_MESH_RESOLUTION,
                 loop: bool = True) -> Path:
    """Write a self-contained replay of `runs` to `path` (HTML) and return the path.

    fps: keyframes per simulated second (the animation plays in real time). mesh_resolution:
    vertex-clustering cell in m for visual meshes (None keeps them whole). loop: repeat forever.
    """
    scene.import_meshcat()
    import meshcat.geometry as mg

    if not runs:
        raise ParameterError("write_replay needs at least one run")
    if not (isinstance(fps, int) and 1 <= fps <= 240):
        raise ParameterError(f"fps must be an integer in 1..240, got {fps!r}")
    checked = [_checked(run) for run in runs]
    duration = max(float(t[-1] - t[0]) for t, *_ in checked)
    frames = int(np.floor(duration * fps + 1e-9)) + 1
    times = np.arange(frames) / fps

    vis, recorder = scene.recording_visualizer()
    in_space = all(not any(run.robot.gravity) for run in runs)
    top_view = all(scene.is_planar_top_view(run.robot) for run in runs)
    root = vis["replay"]

    animations = []
    cloud = []
    runs_meta = []
    used_names: set[str] = set()
    for index, (run, (t, q, x, x_d)) in enumerate(zip(runs, checked)):
        robot = _display_robot(run.robot)
        color = scene.RUN_COLORS[index % len(scene.RUN_COLORS)]
        name = scene.sanitize(run.label)
        while name in used_names:
            name += f"_{index}"
        used_names.add(name)
        group = root[name]
        offset = np.asarray(run.offset, dtype=float).reshape(3)
        placement = np.eye(4)
        placement[:3, 3] = offset
        group.set_transform(placement)

        # Robot: geometry once, then one clip per moving body; frame 0 shown as the static pose.
        nodes = scene.draw_robot(group["robot"], robot, resolution=mesh_resolution)
        run_times = np.minimum(times, t[-1] - t[0])
        q = robot.unwrapped(q)  # continuous joints: interpolate the short way, not across +-pi
        q_grid = _resample(t, q, run_times)
        poses = robot.body_poses(robot.configurations(q_grid))
        body_paths = []
        for b, joint in enumerate(robot.moving_joints):
            node = nodes[joint]
            node.set_transform(poses[0, b])
            positions = poses[:, b, :3, 3]
            quats = scene.quaternions_xyzw(poses[:, b, :3, :3])
            animations.append({"path": node.path.lower(), "clip": _clip(fps, positions, quats)})
            body_paths.append(node.path.lower())
        cloud.append(poses[:, :, :3, 3].reshape(-1, 3) + offset)

        # Paths: desired (green) and traced (run colour), decimated polylines.
        keep = _decimate(len(t), MAX_PATH_POINTS)
        fill = scene.frame_positions(robot, robot.configurations(q[keep]))
        traced = scene.task_points_3d(robot, run.robot, x[keep], fill)
        desired = scene.task_points_3d(robot, run.robot, x_d[keep], fill)
        scene.draw_line(group["desired_path"], desired, scene.DESIRED_COLOR)
        scene.draw_line(group["traced_path"], traced, color)
        cloud.extend([traced + offset, desired + offset])

        # The desired point, animated along the desired path.
        extent = scene.reach_extent(np.vstack([poses[:, :, :3, 3].reshape(-1, 3), traced, desired]))
        marker = group["target"]
        marker.set_object(mg.Sphere(max(0.008, 0.012 * extent)),
                          mg.MeshLambertMaterial(color=scene.DESIRED_COLOR))
        fill_grid = scene.frame_positions(robot, robot.configurations(q_grid))
        target = scene.task_points_3d(robot, run.robot, _resample(t, x_d, run_times), fill_grid)
        start = np.eye(4)
        start[:3, 3] = target[0]
        marker.set_transform(start)
        animations.append({"path": marker.path.lower(),
                           "clip": _clip(fps, target, np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1)))})

        # Pose tasks: the task frame's orientation as a triad riding on the traced point.
        if run.rotation is not None and x.shape[1] == 3:
            rotation = np.asarray(run.rotation, dtype=float).reshape(-1, 3, 3)
            nearest = np.clip(np.searchsorted(t - t[0], run_times), 0, len(rotation) - 1)
            triad = group["task_frame"]
            triad.set_object(mg.triad(max(0.03, 0.08 * extent)))
            traced_grid = scene.task_points_3d(robot, run.robot, _resample(t, x, run_times),
                                               fill_grid)
            first = np.eye(4)
            first[:3, :3], first[:3, 3] = rotation[nearest[0]], traced_grid[0]
            triad.set_transform(first)
            animations.append({"path": triad.path.lower(), "clip": _clip(
                fps, traced_grid, scene.quaternions_xyzw(rotation[nearest]))})

        # Label next to the run.
        points = np.vstack([poses[:, :, :3, 3].reshape(-1, 3), traced])
        if top_view:
            where = [float(np.mean(points[:, 0])), float(points[:, 1].min() - 0.25 * extent), 0.0]
        else:
            where = [float(np.mean(points[:, 0])), float(np.mean(points[:, 1])),
                     float(points[:, 2].max() + 0.15 * extent)]
        scene.draw_label(group["label"], run.label, where,
                         size=(0.5 if top_view else 0.35) * extent, top_view=top_view)
        cloud.append(np.asarray([where]) + offset)

        runs_meta.append({
            "label": run.label, "name": name, "robot": run.robot.name,
            "color": f"#{color:06x}", "offset": [float(v) for v in offset],
            "duration": float(t[-1] - t[0]), "samples": int(len(t)),
            "bodies": body_paths, "target": marker.path.lower(),
        })

    everything = np.vstack(cloud)
    low, high = everything.min(axis=0), everything.max(axis=0)
    scene.frame_scene(vis, root, (low + high) / 2.0, scene.reach_extent(everything), top_view,
                      floor=not in_space)

    recorder.send_lowered({
        "type": "set_animation", "path": "", "animations": animations,
        "options": {"play": True, "loopMode": _LOOP_REPEAT,
                    "repetitions": float("inf") if loop else 1, "clampWhenFinished": True},
    })
    meta = {
        "format": REPLAY_FORMAT, "title": title or " vs ".join(r.label for r in runs),
        "fps": fps, "frames": frames, "duration": duration, "runs": runs_meta,
        "mesh_resolution": mesh_resolution,
    }
    document = render_html(meta, recorder.commands())
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(document, encoding="utf-8")
    return out


__all__ = ["MAX_PATH_POINTS", "REPLAY_FORMAT", "ReplayRun", "read_replay", "replay_summary",
           "side_by_side", "write_replay"]
