"""Measure `run URDF --frame F --payload 1 --tool-offset 0,0,0.1 --param-error 0.3` (20 s, ABTTC
and AJAC, defaults otherwise) on the URDFs tried for issue 9, one run at a time, and print a
Markdown table: RMS error over 10-20 s, worst joint torque / effort limit, diverged, wall time
of the whole command (set-up, placement search and simulation) and of the simulation alone.

    python benchmarks/measure_any_arm.py [--duration 20] [--out DIR]

Not part of the test suite: it takes minutes and the numbers depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cases():
    import pybullet_data

    data = Path(pybullet_data.getDataPath())
    return [
        ("arm5 fixture (continuous elbow, prismatic, mimic fingers)",
         ROOT / "tests/fixtures/arm5_continuous_prismatic.urdf", "tool"),
        ("pybullet kuka_iiwa/model.urdf", data / "kuka_iiwa/model.urdf", "lbr_iiwa_link_7"),
        ("pybullet xarm/xarm6_robot.urdf", data / "xarm/xarm6_robot.urdf", "link6"),
        ("pybullet franka_panda/panda.urdf", data / "franka_panda/panda.urdf",
         "panda_grasptarget"),
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="any_arm_"))
    rows = []
    for label, urdf, frame in cases():
        for controller in ("abttc", "ajac"):
            directory = out / f"{urdf.stem}_{controller}"
            command = [sys.executable, "-m", "adaptive_tracking", "run", str(urdf), "--frame",
                       frame, "--payload", "1", "--tool-offset", "0,0,0.1", "--param-error",
                       "0.3", "--controller", controller, "--duration", str(args.duration),
                       "--no-replay", "--no-figures", "--out", str(directory)]
            started = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True)
            wall = time.perf_counter() - started
            if done.returncode not in (0, 1):
                rows.append((label, frame, controller, None, done.stderr.strip()))
                print(f"{label} {controller}: {done.stderr.strip()}", file=sys.stderr)
                continue
            entry = json.loads((directory / "metrics.json").read_text())[controller]
            meta = entry["meta"]
            rows.append((label, frame, controller, {
                "joints": len(meta["joint_names"]),
                "locked": meta["locked_joints"],
                "rms_tail_mm": entry["rms_error_tail"] * 1000,
                "max_tail_mm": entry["max_error_tail"] * 1000,
                "torque_ratio": entry["max_torque_ratio"],
                "diverged": entry["diverged"],
                "command_s": wall,
                "simulation_s": entry["wall_time_s"],
                "search": meta["placement_search"],
            }, None))
            print(label, controller, json.dumps(rows[-1][3]), flush=True)
    print()
    print("| robot | frame | joints | controller | RMS 10-20 s (mm) | max 10-20 s (mm) | "
          "torque / limit | diverged | command (s) | simulation (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, frame, controller, r, error in rows:
        if r is None:
            print(f"| {label} | {frame} | | {controller} | refused: {error} | | | | | |")
            continue
        print(f"| {label} | {frame} | {r['joints']} | {controller.upper()} | "
              f"{r['rms_tail_mm']:.3f} | {r['max_tail_mm']:.3f} | {r['torque_ratio']:.0%} | "
              f"{'yes' if r['diverged'] else 'no'} | {r['command_s']:.1f} | "
              f"{r['simulation_s']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
