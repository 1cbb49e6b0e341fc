"""Long-run learning check (issue 17, items 1, 3 and 4): the MuJoCo panda with a 1 kg payload on a
0.1 m tool, 30 % parameter error, Coulomb 1 N m, viscous 0.5 N m s/rad, armature 0.1 kg m^2, a
1 kHz sampled controller, for `--duration` seconds; prints, per `--window` seconds, the RMS and
peak task error, and at the end (and at `--checkpoints`) the estimates' physicality, the tool
estimate's error, the joint-term estimates and the fraction of 1000 random configurations where
the estimated mass matrix M_hat(q) is positive definite.

    nice python benchmarks/long_run.py --duration 120 --adaptation physical
    nice python benchmarks/long_run.py --duration 20 --adaptation box --controller ajac
    nice python benchmarks/long_run.py --duration 20 --friction 0,0 --armature 0   # frictionless
    nice python benchmarks/long_run.py --duration 60 --sines --composite 5 --plant pinocchio \
        --coulomb-model tanh                       # composite adaptation, exact structure
    nice python benchmarks/long_run.py --duration 600 --checkpoints 20,120,300 \
        --kinematic-prediction 9                   # issue 17 item 4: the tool estimate held

Each window line also gives the smallest and largest tool-offset estimate error over its logged
ticks (`--kinematic-prediction RHO`, `--kinematic-leakage SIGMA[,EPS[,T]]`: the kinematic law's
options, docs/guide/learning.md).

Run it from the repository root with PYTHONPATH=. (the script's own directory, not the root, is
on sys.path, so without it the installed package is imported, not this tree's).

M_hat(q) e_i = Y_d(q, 0, 0, e_i) theta_hat - Y_d(q, 0, 0, 0) theta_hat (FACTS.md), with the
joint terms' armature included (what the controller's model holds).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def mass_matrix_pd_fraction(control_model, theta_d, samples=1000, seed=7):
    """(fraction of random configurations with M_hat(q) positive definite, lowest eigenvalue)."""
    from adaptive_tracking.controllers.default_gains import estimated_mass_matrix

    configurations = control_model.coordinates.random_configurations(samples, seed=seed)
    lowest = np.array([np.linalg.eigvalsh(estimated_mass_matrix(control_model, q, theta_d))[0]
                       for q in configurations])
    return float(np.mean(lowest > 0)), float(lowest.min())


def joint_terms(names, theta):
    out = {}
    for kind in ("armature", "viscous", "coulomb"):
        values = [float(v) for n, v in zip(names, theta) if n.endswith("." + kind)]
        if values:
            out[kind] = [round(v, 4) for v in values]
    return out


def report_estimates(scenario, result, index, label):
    control_model = scenario.control_model
    theta_d = result.theta_d_hat[index]
    theta_k = result.theta_k_hat[index]
    fraction, lowest = mass_matrix_pd_fraction(control_model, theta_d)
    names_k = control_model.kinematic_parameter_names
    offsets = [j for j, n in enumerate(names_k) if ".offset_" in n]
    tool_error = float(np.linalg.norm(theta_k[offsets] - scenario.truth.theta_k[offsets]))
    physical = None
    full = result.extras.get("full_dynamic_hat")
    law = getattr(scenario.controller, "physical", None)
    if full is not None and law is not None:
        physical = bool(law.physical(full[index]))
    if full is not None:  # the full joint terms themselves (base ones may regroup inertias)
        terms = joint_terms(control_model.dynamic.full_parameter_names, full[index])
    else:
        terms = joint_terms(control_model.dynamic_parameter_names, theta_d)
    error = float(np.linalg.norm(theta_d - scenario.truth.theta_d) / np.linalg.norm(scenario.truth.theta_d))
    print(f"[{label} t={result.t[index]:.1f}s] M_hat PD on {fraction * 100:.1f} % of 1000 random "
          f"configurations (lowest eigenvalue {lowest:.3g} kg m^2); tool-offset estimate error "
          f"{tool_error * 1e3:.2f} mm; base-parameter error {error:.3f} of |theta|; "
          f"physical (links PD, joint terms >= 0): {physical}")
    print(f"    joint-term estimates ({'full' if full is not None else 'base'}): {json.dumps(terms)}")


def sines_path(duration: float) -> str:
    """A waypoint file (t, x, y, z every 50 ms) of a sum of sines around the panda's rest tool
    point: x 6 cm at 1 rad/s + 3 cm at 2.3, y 6 cm at 1.3 + 3 cm at 3.1, z 5 cm at 0.7 + 2 cm at
    1.9 (a path that excites all three axes); returns its path (a temporary file)."""
    import tempfile

    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    center = build_scenario(ScenarioConfig(robot="panda", duration=0.01, payload=1.0,
                                           tool_offset=(0.0, 0.0, 0.1))).placement.center
    t = np.arange(0.0, duration + 1e-9, 0.05)
    x = center[0] + 0.06 * np.sin(1.0 * t) + 0.03 * np.sin(2.3 * t + 0.5)
    y = center[1] + 0.06 * np.sin(1.3 * t + 1.0) + 0.03 * np.sin(3.1 * t)
    z = center[2] + 0.05 * np.sin(0.7 * t + 2.0) + 0.02 * np.sin(1.9 * t + 1.0)
    handle = tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False)
    with handle:
        np.savetxt(handle, np.column_stack([t, x, y, z]), delimiter=",", header="t,x,y,z",
                   comments="")
    return handle.name


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--window", type=float, default=100.0)
    parser.add_argument("--controller", default="abttc")
    parser.add_argument("--adaptation", default="physical", choices=("physical", "box", "plain"))
    parser.add_argument("--friction", default="1,0.5")
    parser.add_argument("--armature", default="0.1")
    parser.add_argument("--no-model-friction", action="store_true")
    parser.add_argument("--coulomb-width", type=float, default=None,
                        help="rad/s: the model's Coulomb width (default: ScenarioConfig's)")
    parser.add_argument("--plant", default="mujoco")
    parser.add_argument("--trajectory", default="circle")
    parser.add_argument("--checkpoints", default="20", help="times (s) to report estimates at")
    parser.add_argument("--gains", default="", help="name=value,... gain overrides")
    parser.add_argument("--composite", type=float, default=None, metavar="LAMBDA",
                        help="composite adaptation with this filter bandwidth (1/s)")
    parser.add_argument("--composite-weight", type=float, default=1.0)
    parser.add_argument("--kinematic-prediction", type=float, default=None, metavar="RHO",
                        help="weight of the kinematic prediction error x' - Y_k theta_k_hat in "
                             "the theta_k law (gain divided by 1 + RHO); 0 for none")
    parser.add_argument("--kinematic-leakage", default=None, metavar="SIGMA[,EPS[,T]]",
                        help="excitation-aware leakage of theta_k_hat toward its prior along "
                             "unexcited directions (controllers.excitation); 'off' for none")
    parser.add_argument("--size", type=float, default=0.1, help="path size, m")
    parser.add_argument("--waypoints", default=None, metavar="CSV",
                        help="track this path (t,x,y,z; trajectory 'waypoints')")
    parser.add_argument("--sines", action="store_true",
                        help="track a sum of sines in all three axes around the rest tool point "
                             "(an exciting path; written as a waypoint file, see sines_path)")
    parser.add_argument("--coulomb-model", choices=("soft", "tanh"), default="soft",
                        help="the truth's Coulomb friction: MuJoCo's frictionloss (soft, the "
                             "MuJoCo plant) or the model's own tanh(q'/0.05) (exact structure; "
                             "Pinocchio plant)")
    args = parser.parse_args(argv)

    from adaptive_tracking.scenario.build import ScenarioConfig, build_scenario

    if args.sines:
        args.waypoints = sines_path(args.duration + 10.0)
    if args.waypoints:
        args.trajectory = "waypoints"
    gains = tuple((k, float(v)) for k, v in (p.split("=") for p in args.gains.split(",") if p))
    config = ScenarioConfig(
        robot="panda", controller=args.controller, trajectory=args.trajectory,
        duration=args.duration, payload=1.0, tool_offset=(0.0, 0.0, 0.1), param_error=0.3,
        rate=1000.0, plant=args.plant, friction=args.friction, armature=args.armature,
        truth_friction="none", model_friction=not args.no_model_friction, projection=True,
        adaptation=args.adaptation, log_every=0.01, gains=gains, composite=args.composite,
        composite_weight=args.composite_weight, size=args.size, waypoints=args.waypoints,
        kinematic_leakage=args.kinematic_leakage, kinematic_prediction=args.kinematic_prediction,
        **({} if args.coulomb_width is None else {"coulomb_width": args.coulomb_width}))
    start = time.perf_counter()
    scenario = build_scenario(config)
    if args.coulomb_model == "tanh":  # the truth's friction as the model writes it
        from adaptive_tracking.scenario.physics import apply_physics, physics_of
        from adaptive_tracking.simulation.friction import JointFriction
        import dataclasses

        given = JointFriction.from_text(args.friction, args.armature)
        physics = dataclasses.replace(physics_of(config), friction=JointFriction(
            coulomb=given.coulomb, viscous=given.viscous, armature=given.armature,
            coulomb_model="tanh", coulomb_width=0.05))
        scenario = apply_physics(scenario, physics)
    result = scenario.simulate()
    wall = time.perf_counter() - start
    error = np.linalg.norm(result.x - result.x_d, axis=1)
    print(f"{args.controller} / {args.adaptation} / friction {args.friction} armature "
          f"{args.armature}: {args.duration:g} s in {wall:.0f} s wall, diverged={result.diverged}")
    t = result.t
    rms_10_20 = float(np.sqrt(np.mean(error[(t >= 10) & (t <= 20)] ** 2))) if t[-1] >= 20 else None
    if rms_10_20 is not None:
        print(f"RMS (10-20 s): {rms_10_20 * 1e3:.3f} mm")
    edges = np.arange(0.0, t[-1] + 1e-9, args.window)
    if edges[-1] < t[-1] - 1e-9:
        edges = np.append(edges, t[-1])
    windows = [(0.0, 20.0), (20.0, min(100.0, t[-1]))] if t[-1] > 20 else []
    windows += list(zip(edges[:-1], edges[1:]))
    names_k = scenario.control_model.kinematic_parameter_names
    offsets = [j for j, n in enumerate(names_k) if ".offset_" in n]
    tool = np.linalg.norm(result.theta_k_hat[:, offsets] - scenario.truth.theta_k[offsets], axis=1)
    for a, b in windows:
        mask = (t >= a) & (t <= b)
        if mask.sum() < 2:
            continue
        print(f"  window {a:6.1f}-{b:6.1f} s: RMS {np.sqrt(np.mean(error[mask] ** 2)) * 1e3:.3f} mm, "
              f"peak {error[mask].max() * 1e3:.3f} mm; tool-offset error {tool[mask].min() * 1e3:.1f}"
              f"-{tool[mask].max() * 1e3:.1f} mm (every logged tick)")
    for checkpoint in [float(v) for v in args.checkpoints.split(",") if v]:
        if checkpoint < t[-1]:
            report_estimates(scenario, result, int(np.searchsorted(t, checkpoint)), "checkpoint")
    report_estimates(scenario, result, -1, "end")
    learning = scenario.metrics(result)["learning"]
    error = learning["base_parameter_error"]
    print(f"base-parameter error |theta_hat - theta|: start {error['start']:.3f}, end "
          f"{error['end']:.3f} (relative {error['relative_start']:.3f} -> "
          f"{error['relative_end']:.3f}, falls {error['fall_factor']:.2f}x)")
    print("    relative over time: " + ", ".join(
        f"{t:.0f}s {e:.3f}" for t, e in error["relative_over_time"]))
    prediction = learning["torque_prediction_rms_n_m"]
    print("torque prediction RMS per joint (N m, filtered, last quarter): final "
          + str([round(v, 3) for v in prediction["final_estimate"]]) + ", initial "
          + str([round(v, 3) for v in prediction["initial_estimate"]]))
    print("every logged estimate physical: "
          f"{learning['estimates_physical_every_logged_tick']}")
    print(f"payload estimate {learning['payload_estimate_kg']} kg (true "
          f"{learning['payload_true_kg']} kg; {learning['payload_assumption']})")


if __name__ == "__main__":
    main()
