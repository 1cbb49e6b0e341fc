"""Issue 10's "Done when" runs: ABTTC and AJAC on the MuJoCo plant with joint friction and
armature, with and without the model's friction/armature columns and the drift projection, and
with a camera. Prints one table (ABTTC and AJAC side by side) and writes it as JSON.

Setting (the issue's): panda, unknown 1 kg payload on a 0.1 m tool, 30 % parameter error, 10 cm
circle, 1 kHz sampled-data controller, damping 0.5 N m s/rad and armature 0.1 kg m^2 on every
joint, MuJoCo's frictionloss (Coulomb) 1 or 2 N m.

    python benchmarks/friction_study.py [--cases coulomb1,coulomb2,camera,disturbance,before1,before2]
                                        [--duration 20] [--disturbance-duration 600] [--json FILE]

Columns: RMS task error over 10-20 s (for the disturbance case: over the last half), the largest
error there, whether any joint torque reached its effort limit after 2 s, the largest kinematic
estimate error |theta_k_hat - theta_k| (m) against its initial value, whether every estimate
stayed inside its projection bounds, and the wall time.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.scenario import ScenarioConfig, build_scenario
from adaptive_tracking.scenario.physics import Physics, apply_physics
from adaptive_tracking.simulation.friction import JointFriction
from adaptive_tracking.simulation.sensors import CameraModel

CASES = {
    # name: (Coulomb N m, model terms + projection, camera, disturbance)
    "before1": (1.0, False, False, "none"),
    "before2": (2.0, False, False, "none"),
    "coulomb1": (1.0, True, False, "none"),
    "coulomb2": (2.0, True, False, "none"),
    "camera": (1.0, True, True, "none"),
    "disturbance": (1.0, True, False, "paper"),
}


def run_case(name: str, duration: float, base_cache: dict) -> dict:
    coulomb, protected, camera, disturbance = CASES[name]
    config = ScenarioConfig(robot="panda", payload=1.0, tool_offset=(0.0, 0.0, 0.1),
                            param_error=0.3, rate=1000.0, duration=duration,
                            disturbance=disturbance,
                            # every tick on short runs (saturation is read from the log); a
                            # 600 s run logs every 10 ms (memory, and V2 per logged row)
                            log_every=1e-3 if duration <= 60 else 1e-2)
    key = (duration, disturbance)
    if key not in base_cache:
        base_cache[key] = build_scenario(config)
    base = base_cache[key]
    physics = Physics(
        plant="mujoco",
        friction=JointFriction(coulomb=coulomb, viscous=0.5, armature=0.1),
        model_terms=JointTerms() if protected else None,
        projection=protected,
        camera=CameraModel(rate=100.0, latency=0.01, noise=2e-4, seed=0) if camera else None,
    )
    row = {"case": name, "coulomb_Nm": coulomb, "model_terms_and_projection": protected,
           "camera": camera, "disturbance": disturbance, "duration_s": duration}
    model = None
    for controller in ("abttc", "ajac"):
        scenario = apply_physics(base, physics, controller=controller, control_model=model)
        model = scenario.control_model
        clock = time.perf_counter()
        result = scenario.simulate()
        wall = time.perf_counter() - clock
        row[controller] = summarize(scenario, result, duration, wall)
    return row


def summarize(scenario, result, duration: float, wall: float) -> dict:
    t = result.t
    error = np.linalg.norm(result.x - result.x_d, axis=1)
    start = 10.0 if duration <= 20.0 else duration / 2
    tail = t >= start - 1e-9
    limit = np.asarray(scenario.true_plant.effort_limit, dtype=float)
    late = t >= 2.0
    saturated = np.abs(result.tau[late]) >= limit * (1 - 1e-9)
    joints = sorted({int(j) + 1 for j in np.flatnonzero(saturated.any(axis=0))})
    kinematic_error = np.linalg.norm(result.theta_k_hat - scenario.truth.theta_k, axis=1)
    controller = scenario.controller
    inside = True
    for bounds, estimates in ((controller.kinematic_bounds, result.theta_k_hat),
                              (controller.dynamic_bounds, result.theta_d_hat)):
        if bounds is not None:
            inside = inside and all(bounds.contains(th) for th in estimates)
    # long runs: the RMS error per sixth of the run, to show it stays bounded
    windows = None
    if duration > 60:
        edges = np.linspace(0.0, duration, 7)
        windows = [1e3 * float(np.sqrt(np.mean(error[(t >= a) & (t < b)] ** 2)))
                   for a, b in zip(edges[:-1], edges[1:]) if np.any((t >= a) & (t < b))]
    return {
        "rms_by_window_mm": windows,
        "diverged": bool(result.diverged),
        "diverged_at": result.diverged_at,
        "rms_error_mm": 1e3 * float(np.sqrt(np.mean(error[tail] ** 2))) if tail.any() else None,
        "max_error_mm": 1e3 * float(np.max(error[tail])) if tail.any() else None,
        "saturated_joints_after_2s": joints,
        "kinematic_error_initial_mm": 1e3 * float(kinematic_error[0]),
        "kinematic_error_max_mm": 1e3 * float(np.max(kinematic_error)),
        "estimates_inside_bounds": inside if controller.kinematic_bounds is not None else None,
        "wall_s": wall,
    }


def print_table(rows) -> None:
    header = ("case", "ctrl", "RMS mm", "max mm", "sat>2s", "kin err 0 -> max mm", "in bounds",
              "wall s")
    print(" | ".join(header))
    for row in rows:
        for controller in ("abttc", "ajac"):
            r = row[controller]
            rms = "div" if r["rms_error_mm"] is None else f"{r['rms_error_mm']:.3f}"
            peak = "-" if r["max_error_mm"] is None else f"{r['max_error_mm']:.3f}"
            print(" | ".join([
                row["case"], controller, rms + (" (diverged)" if r["diverged"] else ""), peak,
                ",".join(map(str, r["saturated_joints_after_2s"])) or "none",
                f"{r['kinematic_error_initial_mm']:.0f} -> {r['kinematic_error_max_mm']:.0f}",
                str(r["estimates_inside_bounds"]), f"{r['wall_s']:.1f}"]), flush=True)
            if r.get("rms_by_window_mm"):
                print(f"    {controller} RMS by sixths of the run (mm): "
                      + ", ".join(f"{v:.2f}" for v in r["rms_by_window_mm"]), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="coulomb1,coulomb2,camera,disturbance")
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--disturbance-duration", type=float, default=600.0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows, cache = [], {}
    for name in args.cases.split(","):
        duration = args.disturbance_duration if name == "disturbance" else args.duration
        row = run_case(name, duration, cache)
        rows.append(row)
        print_table([row])
        if args.json:
            with open(args.json, "w") as stream:
                json.dump(rows, stream, indent=1)


if __name__ == "__main__":
    main()
