"""A user's path from a CSV file: `read_waypoints(path, task_axes)` checks the file and returns
the `trajectories.Waypoints` through its points, with one-line notes about what it ignored.

The file has a header row naming its columns, then one waypoint per row:

    t,x,y,z
    0.0,0.40,0.00,0.45
    2.0,0.40,0.10,0.45
    ...

t in s (strictly increasing, starting at >= 0), x y z in m in the world frame (the task axes'
columns are required; a position column outside a planar task's axes is ignored with a note).
Orientation columns (qw qx qy qz, rx ry rz, roll pitch yaw) are accepted and ignored with a
note until pose tasks exist. Blank lines and lines starting with '#' are skipped. Any problem
raises `TrajectoryError` naming the file and its line: missing file, bad header, wrong number
of values, a value that is not a finite number, t not increasing, fewer than 2 points.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adaptive_tracking.exceptions import TrajectoryError

ORIENTATION_COLUMNS = ("qw", "qx", "qy", "qz", "rx", "ry", "rz", "roll", "pitch", "yaw")
POSITION_COLUMNS = ("x", "y", "z")


@dataclass
class WaypointFile:
    """A checked waypoint file: its path, the trajectory through it, and notes to print."""

    path: Path
    trajectory: object  # trajectories.Waypoints
    notes: list[str] = field(default_factory=list)

    def describe(self) -> dict:
        return {"file": str(self.path), **self.trajectory.describe(), "notes": list(self.notes)}


def read_waypoints(path, task_axes: str) -> WaypointFile:
    """Read and check `path` (see the module docstring) for a task along `task_axes` ('xyz',
    'xy', ...); returns the WaypointFile."""
    from adaptive_tracking.references.trajectories import Waypoints

    path = Path(path)
    if not path.is_file():
        raise TrajectoryError(f"waypoint file {path} not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise TrajectoryError(f"waypoint file {path} cannot be read ({error})") from error
    rows = [(number, row) for number, row in
            enumerate(csv.reader(text.splitlines()), start=1)
            if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")]
    if not rows:
        raise TrajectoryError(f"waypoint file {path} is empty: expected a header t,x,y,z")
    header_line, header = rows[0]
    names = [c.strip().lower() for c in header]
    expected = "t," + ",".join(task_axes)
    for name in names:
        if name not in ("t",) + POSITION_COLUMNS + ORIENTATION_COLUMNS:
            raise TrajectoryError(
                f"{path} line {header_line}: unknown column {name!r} in the header (expected "
                f"{expected}, optionally orientation columns qw,qx,qy,qz)")
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise TrajectoryError(f"{path} line {header_line}: column {duplicated[0]!r} appears twice")
    missing = [n for n in ("t",) + tuple(task_axes) if n not in names]
    if missing:
        raise TrajectoryError(
            f"{path} line {header_line}: the header lacks column(s) {', '.join(missing)} "
            f"(expected {expected})")
    notes = []
    ignored_orientation = [n for n in names if n in ORIENTATION_COLUMNS]
    if ignored_orientation:
        notes.append(f"note: {path.name}: orientation columns {','.join(ignored_orientation)} "
                     "ignored (position tasks only for now)")
    ignored_position = [n for n in names if n in POSITION_COLUMNS and n not in task_axes]
    if ignored_position:
        notes.append(f"note: {path.name}: column(s) {','.join(ignored_position)} ignored (the "
                     f"task axes are {task_axes})")
    wanted = ["t"] + list(task_axes)
    index = [names.index(n) for n in wanted]
    values = []
    for number, row in rows[1:]:
        if len(row) != len(names):
            raise TrajectoryError(f"{path} line {number}: expected {len(names)} values "
                                  f"({','.join(names)}), got {len(row)}")
        entry = []
        for column, k in zip(wanted, index):
            cell = row[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise TrajectoryError(
                    f"{path} line {number}: {cell!r} in column {column!r} is not a number"
                ) from None
            if not np.isfinite(value):
                raise TrajectoryError(f"{path} line {number}: column {column!r} is not finite "
                                      f"({cell})")
            entry.append(value)
        if values and entry[0] <= values[-1][1][0]:
            raise TrajectoryError(
                f"{path} line {number}: t={entry[0]:g} s does not increase (the row before has "
                f"t={values[-1][1][0]:g} s)")
        if not values and entry[0] < 0:
            raise TrajectoryError(f"{path} line {number}: t={entry[0]:g} s; times start at >= 0 s")
        values.append((number, entry))
    if len(values) < 2:
        raise TrajectoryError(f"waypoint file {path} has {len(values)} waypoint(s); at least 2 "
                              "are needed")
    data = np.array([entry for _, entry in values])
    return WaypointFile(path=path, trajectory=Waypoints(data[:, 0], data[:, 1:]), notes=notes)
