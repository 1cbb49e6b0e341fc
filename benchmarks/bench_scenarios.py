"""Speed of the any-arm scenario: set-up cost and simulated-vs-wall time of a `run`.

    python benchmarks/bench_scenarios.py [--robots panda ur5] [--duration 5] [--repeat 3]

For each robot it prints the median wall time (s) of building the scenario (models, truth,
placement with its inverse-kinematics path check, gains) and of simulating `duration` s of
ABTTC with a 1 kg payload, 0.1 m tool and 30 % parameter error (RK4, dt = 1 ms), and the ratio
wall / simulated time (the issue's goal: a small fraction). Models are built outside the timed
region of the simulation, as `bench` workers cache them.
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["panda", "ur5", "xarm7", "z1",
                                                        "space_robot_2link"])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    from adaptive_tracking.model import robots
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario, default_tool_direction

    print(f"{'robot':<20}{'models (s)':>12}{'scenario (s)':>14}{'simulate (s)':>14}"
          f"{'wall/sim':>10}")
    for name in args.robots:
        model_times, build_times, sim_times = [], [], []
        for _ in range(args.repeat):
            start = time.perf_counter()
            loaded = robots.load(name)
            control_model = PinocchioControlModel(loaded, unknown_tool_offset=True)
            model_times.append(time.perf_counter() - start)
            config = ScenarioConfig(
                robot=name, payload=1.0, param_error=0.3, duration=args.duration,
                tool_offset=tuple(0.1 * default_tool_direction(loaded)),
            )
            start = time.perf_counter()
            scenario = build_scenario(config, loaded, control_model)
            build_times.append(time.perf_counter() - start)
            result = scenario.simulate()
            sim_times.append(result.wall_time_s)
        simulate = statistics.median(sim_times)
        print(f"{name:<20}{statistics.median(model_times):>12.3f}"
              f"{statistics.median(build_times):>14.3f}{simulate:>14.2f}"
              f"{simulate / args.duration:>10.3f}")


if __name__ == "__main__":
    main()
