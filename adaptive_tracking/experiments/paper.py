"""The paper's section 4 reproduced: the 2-link space robot tracking x_d = 1.8 (cos t, sin t) with
ABTTC (Table 2 gains) and AJAC (ref. [9] gains), case 1 without and case 2 with the disturbance
tau_d of eq. 57.

The TRUE plant is always `urdf/space_robot_2link.urdf` (the dynamically equivalent fixed-base 3R
arm of the free-floating robot, Table 1 values) integrated by Pinocchio. What the controllers
know depends on `model`:

    "analytic"  SpaceRobotAnalyticModel: the paper's own parameterization (3 kinematic, 6
                dynamic parameters), initial estimates exactly eq. 55.
    "urdf"      PinocchioControlModel of the same URDF, generic regressors (3 structured
                kinematic parameters = the paper's (V0, V1, V2); 7 base dynamic parameters).
                theta_k_hat(0) is eq. 55 (the same parameters); theta_d_hat(0) is eq. 55's
                (3, 1, 1, 20, 4, 1) mapped onto the 7 base parameters by least squares on the
                regressors over random states (space_robot.fit_paper_initial_estimates), whose
                relative residual is recorded: the paper's t2 and t3 are independent while the
                URDF's base parameters tie t2/t3 = V1/V0, so the map is not exact.

`run_case(...)` runs one case for the chosen controllers and writes into `out_dir` (through the
shared `experiments.writer.RunWriter`): metrics.json ({"abttc": {...}, "ajac": {...}}),
log_<controller>.npz, PNG figures, and replay.html.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass, field

import numpy as np

from adaptive_tracking.controllers import registry
from adaptive_tracking.exceptions import ParameterError
from adaptive_tracking.experiments.writer import RunWriter

CONTROLLERS = registry.names()
# What the paper reports for its case 2: AJAC does not stay stable (a divergence there is the
# reproduced result, not a failure of the run).
EXPECTED_DIVERGENCE = {(2, "ajac")}
MODEL_PATHS = ("urdf", "analytic")
CASES = (1, 2)
ROBOT_NAME = "space_robot_2link"


@dataclass
class PaperSetup:
    """Everything one paper run needs: plant (truth), controller model, initial estimates, truth
    in the controller model's parameterization, trajectory, disturbance, gains."""

    loaded: object
    plant: object
    control_model: object
    model_path: str
    theta_k0: np.ndarray
    theta_d0: np.ndarray
    truth: object
    trajectory: object
    disturbance: object
    q0: np.ndarray
    dq0: np.ndarray
    abttc_gains: object
    ajac_gains: object
    meta: dict = field(default_factory=dict)

    def gains(self, name: str):
        """The published gains of controller `name` (Table 2 for ABTTC, ref. [9]'s for AJAC)."""
        return {"abttc": self.abttc_gains, "ajac": self.ajac_gains}[registry.get(name).name]

    def controller(self, name: str):
        return registry.get(name).build(self.control_model, self.gains(name), self.theta_k0,
                                        self.theta_d0)


def paper_setup(case: int, model_path: str = "urdf") -> PaperSetup:
    """Build the section-4 experiment for `case` (1 or 2) with the controller model `model_path`."""
    from adaptive_tracking.model import robots
    from adaptive_tracking.references.disturbances import PaperDisturbance
    from adaptive_tracking.controllers.gains import ABTTCGains, AJACGains
    from adaptive_tracking.simulation import PinocchioPlant, Truth
    from adaptive_tracking.space_robot import (
        PAPER_EXPERIMENT,
        TABLE1,
        SpaceRobotAnalyticModel,
        fit_paper_initial_estimates,
        paper_dynamic_parameters,
        paper_kinematic_parameters,
    )
    from adaptive_tracking.references.trajectories import Circle

    if case not in CASES:
        raise ParameterError(f"--case {case!r}: the paper has cases 1 (no disturbance) and 2 (disturbance)")
    if model_path not in MODEL_PATHS:
        raise ParameterError(f"--model {model_path!r}: use one of {', '.join(MODEL_PATHS)}")
    experiment = PAPER_EXPERIMENT
    loaded = robots.load(ROBOT_NAME)
    plant = PinocchioPlant.from_loaded(loaded)
    meta: dict = {"model": model_path}
    if model_path == "analytic":
        control_model = SpaceRobotAnalyticModel()
        theta_k0 = np.array(experiment.theta_k_hat0, dtype=float)
        theta_d0 = np.array(experiment.theta_d_hat0, dtype=float)
        truth = Truth(paper_kinematic_parameters(TABLE1), paper_dynamic_parameters(TABLE1))
        meta["parameter_names"] = {"theta_k": control_model.kinematic_parameter_names,
                                   "theta_d": control_model.dynamic_parameter_names}
    else:
        from adaptive_tracking.model.pinocchio_model import PinocchioControlModel

        control_model = PinocchioControlModel(loaded)
        fitted = fit_paper_initial_estimates(control_model)
        theta_k0, theta_d0 = fitted.theta_k_hat0, fitted.theta_d_hat0
        truth = Truth(
            control_model.true_kinematic_parameters(plant.model, loaded.frame_id),
            control_model.true_dynamic_parameters(plant.model),
        )
        meta["parameter_names"] = {"theta_k": control_model.kinematic_parameter_names,
                                   "theta_d": control_model.dynamic_parameter_names}
        meta["initial_estimate_fit"] = {
            "method": "least squares of Y_d(urdf) theta = Y_d(paper) theta_paper over random "
                      "states (space_robot.fit_paper_initial_estimates, seed 0)",
            "theta_k_hat0": theta_k0.tolist(),
            "theta_d_hat0": theta_d0.tolist(),
            "kinematic_residual": float(fitted.kinematic_residual),
            "dynamic_residual": float(fitted.dynamic_residual),
        }
    trajectory = Circle(center=experiment.circle_center, radius=experiment.circle_radius,
                        omega=experiment.circle_angular_rate)
    disturbance = PaperDisturbance() if case == 2 else None
    abttc_gains = ABTTCGains(alpha=experiment.alpha, beta=experiment.beta, eta=experiment.eta,
                             gamma_k=experiment.gamma_k, gamma_d=experiment.gamma_d,
                             mu0=experiment.mu0, nu0=experiment.nu0)
    ajac_gains = AJACGains(alpha=experiment.ajac_alpha, k_v=experiment.ajac_k_v,
                           k_p=experiment.ajac_k_p, k=experiment.ajac_k,
                           l_k=experiment.ajac_l_k, l_d=experiment.ajac_l_d)
    spec = loaded.spec
    meta.update({
        "robot": spec.name,
        "urdf_path": str(spec.urdf_path),
        "display_urdf_path": str(spec.display_urdf_path) if spec.display_urdf_path else None,
        "task_frame": spec.task_frame,
        "task_axes": spec.task_axes,
        "case": case,
        "true_theta_k": np.asarray(truth.theta_k).tolist(),
        "true_theta_d": np.asarray(truth.theta_d).tolist(),
    })
    return PaperSetup(
        loaded=loaded, plant=plant, control_model=control_model, model_path=model_path,
        theta_k0=np.asarray(theta_k0, dtype=float), theta_d0=np.asarray(theta_d0, dtype=float),
        truth=truth, trajectory=trajectory, disturbance=disturbance,
        q0=np.array(experiment.q0, dtype=float), dq0=np.array(experiment.dq0, dtype=float),
        abttc_gains=abttc_gains, ajac_gains=ajac_gains, meta=meta,
    )


def run_controller(setup: PaperSetup, name: str, duration: float, dt: float = 1e-3,
                   log_every: float = 0.01, observer=None, rate: float | None = None,
                   backend: str | None = None):
    """Simulate one controller on the setup (continuous, or sampled at `rate` Hz) on the
    "python" or "compiled" backend; returns (controller, SimulationResult)."""
    from adaptive_tracking.simulation import simulate

    controller = setup.controller(name)
    meta = dict(setup.meta)
    result = simulate(
        setup.plant, controller, setup.trajectory, duration, dt=dt,
        mode="continuous" if rate is None else "sampled", rate=rate,
        disturbance=setup.disturbance, truth=setup.truth, q0=setup.q0, dq0=setup.dq0,
        log_every=log_every, observer=observer, meta=meta, backend=backend,
    )
    return controller, result


def comparison_table(metrics: dict, title: str = "") -> str:
    """A plain-text table of the main metrics, one column per controller, with numbers rounded
    for people (`formatting`: `0.94 s`, `not reached`); metrics.json keeps full precision."""
    from adaptive_tracking.io import formatting

    settle = formatting.settle_time
    number = functools.partial(formatting.significant, missing="-")
    millimetres = functools.partial(formatting.millimetres, missing="-")
    torque = functools.partial(formatting.newton_metres, missing="-")
    wall = functools.partial(formatting.seconds, missing="-")

    def diverged_at(value):
        return "never" if value is None else formatting.seconds(value)

    rows = [
        ("settle time 1 cm", "settle_time_1cm", settle),
        ("settle time 1 mm", "settle_time_1mm", settle),
        ("ISE int|z1|^2 (m^2 s)", "ise", number),
        ("max |z1|, 2nd half", "max_error_tail", millimetres),
        ("RMS |z1|, 2nd half", "rms_error_tail", millimetres),
        ("final |z1|", "final_error", millimetres),
        ("max |tau|", "max_torque", torque),
        ("diverged at", "diverged_at", diverged_at),
        ("Lyapunov max increase", "lyapunov_max_increase", number),
        ("Theorem 1 bound V2(0)/alpha", "theorem1_bound", number),
        ("guaranteed L2 gain (rho=1)", "guaranteed_l2_gain", number),
        ("wall time", "wall_time_s", wall),
    ]
    names = [n for n in metrics if n in CONTROLLERS]
    width = max(len(r[0]) for r in rows) + 2
    lines = [title] if title else []
    lines.append("".ljust(width) + "".join(n.upper().rjust(16) for n in names))
    for label, key, show in rows:
        lines.append(label.ljust(width) + "".join(show(metrics[n].get(key)).rjust(16)
                                                  for n in names))
    return "\n".join(lines)


def _open_live_view(stack: contextlib.ExitStack, setup: PaperSetup):
    """The live view of the robot with one lap of the desired path, or None (see
    viz.live.live_view_or_none)."""
    from adaptive_tracking.viz.live import live_view_or_none

    one_lap = np.linspace(0.0, 2.0 * np.pi / abs(setup.trajectory.omega), 200)
    return live_view_or_none(stack, setup.loaded.spec, setup.trajectory.positions(one_lap))


def run_case(case: int, out_dir, controllers=CONTROLLERS, model_path: str = "urdf",
             duration: float = 40.0, dt: float = 1e-3, log_every: float = 0.01,
             view: bool = False, figures: bool = True, replay: bool = True,
             rate: float | None = None, echo=print, abttc_gains: dict | None = None,
             ajac_gains: dict | None = None, shown_directory=None,
             backend: str | None = None, progress: bool = False,
             figure_process=None) -> RunWriter:
    """Run one case for `controllers` and write the outputs into `out_dir`; returns the
    RunWriter (its `metrics` dict, `results` and `exit_code()`). `abttc_gains` / `ajac_gains`
    override some of the paper's gains ({'eta': 400.0}); `shown_directory` is the name printed
    for `out_dir` (the final directory when the outputs are staged elsewhere); `backend`
    "compiled" runs the closed loop in generated C (adaptive_tracking.compiled), refusing what it
    does not cover before anything is written, "auto" (None: the default) where it can; `progress`: a progress line on stderr while
    each controller simulates, when stderr is a terminal (`io.progress`); `figure_process`: a
    `viz.figure_process.FigureProcess` drawing the figures while this process goes on (the
    caller then calls the writer's `finish()` before using the files)."""
    from adaptive_tracking.io.progress import simulation_progress
    from adaptive_tracking.experiments.preflight import backend_preflight, probe_sampling_rate
    from adaptive_tracking.simulation.metrics import compute_metrics
    from adaptive_tracking.simulation.recording import check_run_fits
    from adaptive_tracking.viz.replay import ReplayRun, side_by_side

    controllers = tuple(registry.get(name).name for name in controllers)
    setup = paper_setup(case, model_path)
    setup.abttc_gains = registry.with_overrides(setup.abttc_gains, abttc_gains, "--abttc-gains")
    setup.ajac_gains = registry.with_overrides(setup.ajac_gains, ajac_gains, "--ajac-gains")
    backend_lines = []
    for name in controllers:  # before anything is written
        check_run_fits(setup.plant, setup.controller(name), duration, dt, rate, log_every)
        # refusals, or auto's choice (and the build), before anything is written
        backend_lines.append(backend_preflight(backend, setup.plant, setup.controller(name),
                                               dt, rate, q0=setup.q0))
        probe_sampling_rate(
            lambda seconds, name=name: run_controller(setup, name, seconds, dt=dt, rate=rate,
                                                      backend=backend)[1],
            rate, duration, what=name.upper())
    writer = RunWriter(out_dir, echo, figure_process=figure_process)
    for line in dict.fromkeys(line for line in backend_lines if line):  # each choice once
        echo(f"case {case}: {line}")
    with contextlib.ExitStack() as stack:
        live = _open_live_view(stack, setup) if view else None
        for name in controllers:
            echo(f"case {case}, {name.upper()} ({model_path} model): simulating {duration:g} s ...")
            observer = live.observer if live is not None else None
            bar = simulation_progress(duration, f"case {case} {name.upper()}", progress)
            try:
                controller, result = run_controller(
                    setup, name, duration, dt=dt, log_every=log_every, rate=rate,
                    observer=observer if bar is None else bar.chain(observer), backend=backend,
                )
            finally:
                if bar is not None:
                    bar.close()
            entry = compute_metrics(result, controller)
            entry["meta"] = {
                "case": case, "model": model_path, "duration": duration, "dt": dt,
                "mode": "continuous" if rate is None else "sampled", "rate": rate,
                "divergence_reason": result.divergence_reason,
                "gains": controller.gains.as_dict(),
                "plant": setup.plant.describe(),
                **({"backend": result.meta["backend"]} if "backend" in result.meta else {}),
                **({"initial_estimate_fit": setup.meta["initial_estimate_fit"]}
                   if "initial_estimate_fit" in setup.meta else {}),
            }
            writer.add(name, result, entry, divergence_expected=(case, name) in EXPECTED_DIVERGENCE)

    if figures:
        writer.figures(truth=setup.truth, case=case,
                       parameter_names=setup.meta.get("parameter_names"),
                       task_axes=setup.loaded.spec.task_axes)
    if replay:
        spec = setup.loaded.spec
        writer.replay(side_by_side([
            ReplayRun(label=name.upper(), robot=spec, t=r.t, q=r.q, x=r.x, x_d=r.x_d)
            for name, r in writer.results.items()]))
    timing = "continuous" if rate is None else f"sampled at {rate:g} Hz"
    echo(comparison_table(writer.metrics,
                          f"case {case} ({'no disturbance' if case == 1 else 'disturbance eq. 57'}),"
                          f" {model_path} model, {duration:g} s, {timing} -> "
                          f"{shown_directory or writer.directory}"))
    return writer
