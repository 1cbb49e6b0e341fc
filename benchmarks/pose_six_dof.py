"""Measure pose tracking on the 6-DOF light-wrist test arms of issue 19 (tests/fixtures/arm6_*):
`run ARM --frame hand --task pose --payload 0.5 --param-error 0.3`, 20 s, continuous and at
`--rate 1000 --friction 1` (1 N m Coulomb in the truth), and print a Markdown table: position
and orientation RMS over the second half, worst joint torque / effort limit, the Lyapunov
function's largest rise, the orientation rows' beta the gain rule chose, the wall time.

    python benchmarks/pose_six_dof.py [--duration 20] [--out DIR] [--extra "--rotation-rate 0.2"]

Not part of the test suite: it takes minutes and the numbers depend on the machine. Done
criterion of issue 19: below 1 mm and 2 mrad RMS on every row.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ARMS = ("arm6_spherical_wrist", "arm6_offset_wrist")
RATES = (("continuous", []), ("1 kHz, Coulomb 1 N m", ["--rate", "1000", "--friction", "1"]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--extra", default="", help="more run flags, one string")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="pose_six_dof_"))
    rows = []
    for arm in ARMS:
        for label, flags in RATES:
            directory = out / f"{arm}_{len(rows)}"
            command = [sys.executable, "-m", "adaptive_tracking", "run",
                       str(ROOT / "tests/fixtures" / f"{arm}.urdf"), "--frame", "hand",
                       "--task", "pose", "--payload", "0.5", "--param-error", "0.3",
                       "--duration", str(args.duration), "--no-replay", "--no-figures",
                       "--overwrite", "--out", str(directory), *flags,
                       *shlex.split(args.extra)]
            started = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
            wall = time.perf_counter() - started
            if done.returncode not in (0, 1):
                print(f"{arm} {label}: {done.stderr.strip()}", file=sys.stderr)
                rows.append((arm, label, None))
                continue
            entry = json.loads((directory / "metrics.json").read_text())["abttc"]
            beta = entry["meta"]["gains"]["beta"]
            rows.append((arm, label, {
                "rms_mm": entry["rms_error_tail"] * 1e3,
                "rms_mrad": entry["rms_orientation_error_tail"] * 1e3,
                "max_mm": entry["max_error_tail"] * 1e3,
                "max_mrad": entry["max_orientation_error_tail"] * 1e3,
                "torque_ratio": entry["max_torque_ratio"],
                "lyapunov_rise": entry["lyapunov_max_increase"],
                "diverged": entry["diverged"],
                "beta_orientation": beta[-1] if isinstance(beta, list) else beta,
                "wall_s": wall,
            }))
            print(arm, label, json.dumps(rows[-1][2]), flush=True)
    print()
    print("| arm | rate | RMS (mm) | RMS (mrad) | max (mm) | max (mrad) | torque / limit | "
          "V2 largest rise | orientation beta | diverged | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for arm, label, r in rows:
        if r is None:
            print(f"| {arm} | {label} | refused | | | | | | | | |")
            continue
        print(f"| {arm} | {label} | {r['rms_mm']:.3f} | {r['rms_mrad']:.3f} | {r['max_mm']:.3f} | "
              f"{r['max_mrad']:.3f} | {100 * r['torque_ratio']:.0f} % | {r['lyapunov_rise']:.2g} | "
              f"{r['beta_orientation']:.3g} | {'yes' if r['diverged'] else 'no'} | {r['wall_s']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
