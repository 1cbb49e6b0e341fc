"""Identification on a synthetic log of a known truth (docs/guide/identification.md's numbers).

    python benchmarks/identification.py [--plant mujoco] [--duration 20] [--coulomb-model tanh]
        [--window auto|0.041] [--out /tmp/identification_bench]

Simulates the panda (1 kg payload at the flange, Coulomb 1 N m, viscous 0.5 N m s/rad, armature
0.1 kg m^2) on an exciting trajectory (`identification.synthetic.generate_log`), writes it as a
real robot log (uneven ticks 0.7-8.8 ms, 5 repeated samples, torque noise 0.05 N m, encoder
noise), runs `adaptive-tracking identify` on it with --feasible, and prints per joint:
the validation RMS of the identified model, of the truth's parameters through the same
pipeline, and the noise floor: the RMS of the noise actually on the resampled validation
torques (the same log without noise, resampled on the same grid, subtracted), so the ratio
identified / floor is what "within 1.2x of the noise floor" measures. Also the relative error
of the identified base parameters against the truth.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", default="mujoco", choices=("mujoco", "pinocchio"))
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--coulomb-model", default="tanh", choices=("tanh", "soft"),
                        help="the truth's Coulomb friction: tanh (width 0.05 rad/s, in the "
                             "model's class) or soft (MuJoCo's frictionloss: stiction)")
    parser.add_argument("--window", default="auto",
                        help="s, or auto (identify's default: chosen by cross-validation)")
    parser.add_argument("--payload", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("/tmp/identification_bench"))
    args = parser.parse_args()

    from adaptive_tracking.model import robots
    from adaptive_tracking.cli import main as cli
    from adaptive_tracking.identification.least_squares import rms
    from adaptive_tracking.identification.logs import Preprocessing, RobotLog, preprocess
    from adaptive_tracking.identification.synthetic import generate_log, write_log_csv
    from adaptive_tracking.simulation.friction import JointFriction

    loaded = robots.load("panda")
    friction = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1,
                             coulomb_model=args.coulomb_model, coulomb_width=0.05)
    start = time.perf_counter()
    exact = generate_log(loaded, args.duration, plant=args.plant, payload=args.payload,
                         friction=friction, seed=args.seed)
    simulated = time.perf_counter() - start
    noisy = exact.with_sensor_noise(seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    log_path = write_log_csv(noisy, args.out / "log.csv")
    np.save(args.out / "truth.npy", exact.truth)
    out = args.out / "identified"
    start = time.perf_counter()
    code = cli(["identify", "panda", str(log_path), "--out", str(out), "--overwrite",
                "--feasible", "--window", str(args.window)])
    identified_in = time.perf_counter() - start
    if code:
        raise SystemExit(code)
    record = json.loads((out / "identification.json").read_text())

    window = float(record["settings"]["preprocessing"]["window_s"])  # the one identify used
    settings = Preprocessing(window=window)
    repeated = noisy.description["repeated_samples"]
    clean = dataclasses.replace(noisy, tau=np.concatenate([exact.tau[:repeated], exact.tau]))
    from adaptive_tracking.identification.least_squares import identify_base_parameters

    filtered = preprocess(RobotLog("noisy", noisy.t, noisy.q, noisy.dq, noisy.tau,
                                   noisy.joint_names), settings)
    noise_free_torque = preprocess(RobotLog("clean", clean.t, clean.q, clean.dq, clean.tau,
                                            clean.joint_names), settings).tau_measured
    result = identify_base_parameters(loaded, filtered, 0.3)
    split = result.split
    floor = rms(filtered.tau_measured[split:] - noise_free_torque[split:])
    truth_prediction = (result.rows @ exact.truth).reshape(filtered.t.size, -1)
    truth_rms = rms(truth_prediction[split:] - filtered.tau_measured[split:])
    identified = np.array(record["validation_rms"])
    feasible = np.array(record["feasible"]["validation_rms"])
    names = [name.replace("panda_", "") for name in record["joint_names"]]
    print(f"panda on {args.plant}, truth Coulomb {args.coulomb_model}, payload {args.payload} kg, "
          f"{args.duration:g} s simulated in {simulated:.1f} s, identified in "
          f"{identified_in:.1f} s, window {window * 1e3:.0f} ms ({args.window})")
    print(f"{'joint':>8} {'floor':>7} {'truth':>7} {'LS':>7} {'LS/flr':>7} {'feas.':>7} "
          f"{'URDF':>7}")
    for j, name in enumerate(names):
        print(f"{name:>8} {floor[j]:7.4f} {truth_rms[j]:7.4f} {identified[j]:7.4f} "
              f"{identified[j] / floor[j]:7.2f} {feasible[j]:7.4f} "
              f"{record['nominal_validation_rms'][j]:7.3f}")
    print(f"{'mean':>8} {floor.mean():7.4f} {truth_rms.mean():7.4f} {identified.mean():7.4f} "
          f"{identified.mean() / floor.mean():7.2f} {feasible.mean():7.4f} "
          f"{np.mean(record['nominal_validation_rms']):7.3f}")
    theta = np.array(record["base_parameters"]["values"])
    print(f"base parameters: relative error |theta - truth| / |truth| = "
          f"{np.linalg.norm(theta - exact.truth) / np.linalg.norm(exact.truth):.3f}; "
          f"physically consistent: LS {record['least_squares_consistency']['consistent']}, "
          f"feasible {record['physically_consistent']}")
    print(f"outputs and log in {args.out}")


if __name__ == "__main__":
    main()
