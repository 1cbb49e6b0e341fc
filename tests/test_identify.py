"""Identification (`adaptive-tracking identify`, adaptive_tracking.identification): reading logs
and refusing bad ones, the Savitzky-Golay derivatives against analytic signals, least squares
recovering a known truth (torques checked against Pinocchio's rnea), the feasible fit's
pseudo-inertias, the command end to end, and identification.json back into initial estimates."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from adaptive_tracking.cli import main as cli
from adaptive_tracking.model.dynamics import JointTerms
from adaptive_tracking.exceptions import LogError, ParameterError
from adaptive_tracking.identification import logs
from adaptive_tracking.identification.synthetic import (
    exciting_trajectory,
    generate_log,
    write_log_csv,
    write_log_npz,
)
from adaptive_tracking.simulation.friction import JointFriction

FRICTION = JointFriction(coulomb=1.0, viscous=0.5, armature=0.1, coulomb_model="tanh",
                         coulomb_width=0.05)


@pytest.fixture(scope="session")
def panda(robot_models):
    return robot_models["panda"][0]


@pytest.fixture(scope="session")
def noisy_log(panda, tmp_path_factory):
    """A 4 s synthetic panda log (Pinocchio plant, 1 kg payload, friction in the model's class)
    written as a real robot writes it: uneven ticks, repeated samples, sensor noise."""
    # a 3 s excitation period, so that 4 s excite every base parameter
    trajectory = exciting_trajectory(panda.coordinates, panda.spec.ready_pose, seed=3, period=3.0)
    exact = generate_log(panda, 4.0, plant="pinocchio", payload=1.0, friction=FRICTION, seed=3,
                         trajectory=trajectory)
    noisy = exact.with_sensor_noise(seed=3)
    directory = tmp_path_factory.mktemp("identify")
    return {"exact": exact, "noisy": noisy, "csv": write_log_csv(noisy, directory / "log.csv"),
            "npz": write_log_npz(noisy, directory / "log.npz"), "directory": directory}


@pytest.fixture(scope="session")
def identified(panda, noisy_log):
    """`identify --feasible` on the noisy log: (record, output directory)."""
    out = noisy_log["directory"] / "out"
    assert cli(["identify", "panda", str(noisy_log["csv"]), "--out", str(out), "--feasible",
                "--validation", "0.25"]) == 0
    return json.loads((out / "identification.json").read_text()), out


# --------------------------------------------------------------------------- reading, refusals


def _tiny_log(joint_names, duration=2.0, rate=1000.0):
    t = np.arange(0.0, duration, 1.0 / rate)
    q = 0.3 * np.sin(np.outer(t, np.arange(1, len(joint_names) + 1)))
    return t, q, np.cos(np.outer(t, np.arange(1, len(joint_names) + 1))), np.ones_like(q)


def _write_csv(path, header, table):
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="")
    return path


@pytest.mark.slow
def test_csv_and_npz_logs_read_the_same(panda, noisy_log):
    names = panda.coordinates.joint_names
    from_csv = logs.read_log(noisy_log["csv"], names)
    from_npz = logs.read_log(noisy_log["npz"], names)
    assert from_csv.joint_names == from_npz.joint_names == tuple(names)
    np.testing.assert_allclose(from_csv.t, from_npz.t, rtol=1e-8)
    for kind in ("q", "dq", "tau"):
        np.testing.assert_allclose(getattr(from_csv, kind), getattr(from_npz, kind), rtol=1e-7,
                                   atol=1e-12)


def test_csv_columns_in_any_order_and_extra_columns_ignored(tmp_path):
    names = ["a", "b"]
    t, q, dq, tau = _tiny_log(names)
    header = ["tau:b", "t", "q:b", "extra", "q:a", "tau:a"]
    table = np.column_stack([tau[:, 1], t, q[:, 1], t * 0, q[:, 0], tau[:, 0]])
    log = logs.read_log(_write_csv(tmp_path / "l.csv", header, table), names)
    np.testing.assert_array_equal(log.q, q)
    assert log.dq is None and log.ignored == ("extra",)


@pytest.mark.parametrize("case, message", [
    ("missing joint", "no column tau:b"),
    ("nan", "q:a is not finite (nan) at row 4"),
    ("time back", "time goes back at row 11"),
    ("partial dq", "dq columns for some joints but not dq:b"),
    ("no t", "no 't' column"),
])
def test_csv_refusals_name_the_problem(tmp_path, case, message):
    names = ["a", "b"]
    t, q, dq, tau = _tiny_log(names)
    header = ["t", "q:a", "q:b", "tau:a", "tau:b"]
    table = np.column_stack([t, q, tau])
    if case == "missing joint":
        header, table = header[:-1], table[:, :-1]
    elif case == "nan":
        table[3, 1] = np.nan
    elif case == "time back":
        table[10, 0] = table[8, 0]
    elif case == "partial dq":
        header, table = header + ["dq:a"], np.column_stack([table, dq[:, 0]])
    elif case == "no t":
        header = ["time"] + header[1:]
    with pytest.raises(LogError, match=message.replace("(", r"\(").replace(")", r"\)")):
        logs.read_log(_write_csv(tmp_path / "l.csv", header, table), names)


@pytest.mark.parametrize("case, message", [
    ("missing joint", "joint 'b' is controlled but not in joint_names"),
    ("missing array", "no array 'tau'"),
    ("shape", "array 'q' has shape"),
    ("inf", "tau:b is not finite"),
])
def test_npz_refusals_name_the_problem(tmp_path, case, message):
    names = ["a", "b"]
    t, q, dq, tau = _tiny_log(names)
    arrays = {"t": t, "q": q, "dq": dq, "tau": tau, "joint_names": np.array(names)}
    if case == "missing joint":
        arrays.update(q=q[:, :1], dq=dq[:, :1], tau=tau[:, :1], joint_names=np.array(["a"]))
    elif case == "missing array":
        del arrays["tau"]
    elif case == "shape":
        arrays["q"] = q[:-1]
    elif case == "inf":
        arrays["tau"] = tau.copy()
        arrays["tau"][5, 1] = np.inf
    np.savez(tmp_path / "l.npz", **arrays)
    with pytest.raises(LogError, match=message):
        logs.read_log(tmp_path / "l.npz", names)


@pytest.mark.parametrize("case, message", [
    ("short", "too short to identify"),
    ("gap", "a gap of 31.0 ms after t = 0.999 s"),
    ("unexcited", "joint 'b' is not excited"),
])
def test_unidentifiable_logs_are_refused(case, message):
    names = ("a", "b")
    t, q, dq, tau = _tiny_log(names, duration=0.8 if case == "short" else 3.0)
    if case == "gap":
        keep = (t < 1.0) | (t >= 1.03)
        t, q, dq, tau = t[keep], q[keep], dq[keep], tau[keep]
    if case == "unexcited":
        q[:, 1] = 0.1
        dq[:, 1] = 0.0
    with pytest.raises(LogError, match=message):
        filtered = logs.preprocess(logs.RobotLog("l", t, q, dq, tau, names))
        logs.check_excitation(filtered)


@pytest.mark.slow
def test_feasible_without_cvxpy_says_which_extra(tmp_path, noisy_log, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "cvxpy", None)  # import cvxpy raises ImportError
    code = cli(["identify", "panda", str(noisy_log["csv"]), "--out", str(tmp_path / "o"),
                "--feasible"])
    error = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in error
    assert "pip install 'adaptive_tracking[identify]'" in error
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_identify_without_cvxpy_and_without_validation(tmp_path, noisy_log, monkeypatch):
    """Least squares needs no cvxpy: physical consistency is then unknown (null), and
    --validation 0 fits on the whole log with no validation score."""
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    out = tmp_path / "o"
    assert cli(["identify", "panda", str(noisy_log["npz"]), "--out", str(out),
                "--validation", "0"]) == 0
    record = json.loads((out / "identification.json").read_text())
    assert record["physically_consistent"] is None and "links" not in record
    assert record["validation_rms"] is None and len(record["training_rms"]) == 7
    assert record["log"]["validation_samples"] == 0
    assert not (out / "identified.urdf").exists() and (out / "torques.png").exists()


def test_identify_refuses_a_bad_log_in_one_line(tmp_path, capsys):
    bad = _write_csv(tmp_path / "bad.csv", ["t", "q:panda_joint1", "tau:panda_joint1"],
                     np.zeros((5, 3)))
    assert cli(["identify", "panda", str(bad), "--out", str(tmp_path / "o")]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("adaptive-tracking identify: error: log ") and "\n" not in error
    assert "no column q:panda_joint2" in error
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- filter


def test_savitzky_golay_derivatives_match_analytic_signals():
    """Uneven, repeated stamps, 8 ms gaps; two sines: q, q', q'' match the analytic ones on the
    uniform grid (zero-phase: a lag of one 1 ms sample would put q' off by up to 0.03 rad/s,
    600 times the tolerance), and the noise estimate of white noise."""
    rng = np.random.default_rng(0)
    gaps = 1e-3 + rng.uniform(-3e-4, 3e-4, 6000)
    gaps[rng.random(6000) < 0.01] = 8e-3
    t = np.concatenate([[0.0, 0.0], np.cumsum(gaps)])
    t = t[t < 5.0]
    w = np.array([2 * np.pi * 0.5, 2 * np.pi * 1.3])
    q = np.column_stack([np.sin(w[0] * t), 0.5 * np.cos(w[1] * t)])
    dq = np.column_stack([w[0] * np.cos(w[0] * t), -0.5 * w[1] * np.sin(w[1] * t)])
    tau = 0.05 * rng.standard_normal(q.shape)
    for logged_dq in (None, dq):
        filtered = logs.preprocess(logs.RobotLog("s", t, q, logged_dq, tau, ("a", "b")))
        assert filtered.facts["repeated_time_stamps_dropped"] == 1
        assert np.allclose(np.diff(filtered.t), 1e-3, rtol=1e-6)
        g = filtered.t
        exact_dq = np.column_stack([w[0] * np.cos(w[0] * g), -0.5 * w[1] * np.sin(w[1] * g)])
        exact_ddq = np.column_stack([-w[0] ** 2 * np.sin(w[0] * g),
                                     -0.5 * w[1] ** 2 * np.cos(w[1] * g)])
        np.testing.assert_allclose(filtered.q, np.column_stack(
            [np.sin(w[0] * g), 0.5 * np.cos(w[1] * g)]), atol=5e-6)
        np.testing.assert_allclose(filtered.dq, exact_dq, atol=5e-5)
        # from q, q'' carries the cubic spline's error across the 8 ms gaps (0.07 rad/s^2 of
        # 34 at most); from a logged q' it is one derivative less
        np.testing.assert_allclose(filtered.ddq, exact_ddq,
                                   atol=0.15 if logged_dq is None else 5e-4)
        # linear resampling between uneven samples averages neighbours: variance x ~2/3
        assert filtered.noise == pytest.approx([0.05 * np.sqrt(2 / 3)] * 2, rel=0.1)


def test_continuous_joint_angles_are_unwrapped():
    t = np.arange(0.0, 3.0, 1e-3)
    angle = 2.0 * t  # turns past pi: logged wrapped into (-pi, pi]
    wrapped = np.angle(np.exp(1j * angle))
    q = np.column_stack([wrapped, 0.3 * np.sin(t)])
    filtered = logs.preprocess(logs.RobotLog("c", t, q, None, np.zeros_like(q), ("c", "r")),
                               continuous=[True, False])
    np.testing.assert_allclose(filtered.dq[:, 0], 2.0, atol=1e-6)
    assert np.ptp(filtered.q[:, 0]) > 5.0


# --------------------------------------------------------------------------- least squares


def test_least_squares_recovers_a_known_truth_exactly(panda):
    """Exact q, q', q'' (no filter), tau from Pinocchio's rnea of a true model with a payload
    plus the joint terms: the base parameters come back to 1e-7 and predict rnea's torques."""
    import pinocchio as pin

    from adaptive_tracking.identification.least_squares import identify_base_parameters
    from adaptive_tracking.scenario import build_true_plant

    truth = build_true_plant(panda, payload_mass=1.5, tool_offset=(0.0, 0.02, 0.08))
    model, data = truth.model, truth.model.createData()
    coordinates = panda.coordinates
    trajectory = exciting_trajectory(coordinates, panda.spec.ready_pose, seed=1)
    t = np.arange(0.0, 6.0, 2e-3)
    q, dq, ddq = (np.array(v) for v in zip(*(trajectory.sample(s) for s in t)))
    armature, viscous, coulomb = 0.1, 0.5, 1.0
    tau = np.array([pin.rnea(model, data, coordinates.configuration(a), b, c)
                    for a, b, c in zip(q, dq, ddq)])
    tau += armature * ddq + viscous * dq + coulomb * np.tanh(dq / 0.05)
    log = logs.FilteredLog("exact", t, q, dq, ddq, tau, tau, tuple(coordinates.joint_names),
                           np.zeros(7))
    result = identify_base_parameters(panda, log, validation=0.3)
    friction = JointFriction(coulomb=coulomb, viscous=viscous, armature=armature).resolve(model)
    expected = result.regressor.base_parameters(model, friction)
    np.testing.assert_allclose(result.theta, expected, rtol=1e-7,
                               atol=1e-7 * np.abs(expected).max())
    np.testing.assert_allclose(result.predicted, tau, atol=1e-8)
    assert max(result.validation_rms) < 1e-8
    assert min(result.nominal_validation_rms) > 0.1  # the URDF's values do not


@pytest.mark.slow
def test_noisy_log_identified_near_its_noise(identified, noisy_log):
    record, out = identified
    truth = noisy_log["exact"].truth
    theta = np.array(record["base_parameters"]["values"])
    assert np.linalg.norm(theta - truth) / np.linalg.norm(truth) < 0.1
    noise = np.array(record["torque_noise_estimate"])
    assert np.all(np.array(record["validation_rms"]) < 4 * noise)
    assert np.mean(record["nominal_validation_rms"]) > 10 * np.mean(record["validation_rms"])
    assert record["log"]["repeated_time_stamps_dropped"] == 5
    assert 0.7 <= record["log"]["smallest_gap_ms"] < record["log"]["largest_gap_ms"] <= 8.8
    assert (out / "torques.png").stat().st_size > 10_000


# --------------------------------------------------------------------------- feasible


@pytest.mark.slow
def test_feasible_links_have_positive_definite_pseudo_inertias(identified, panda):
    pytest.importorskip("cvxpy")
    record, _ = identified
    assert record["physically_consistent"] is True
    assert set(record["links"]) == {f"panda_link{k}" for k in range(1, 8)}
    for name, link in record["links"].items():
        m, c, inertia = link["mass"], np.array(link["com"]), np.array(link["inertia"])
        # pseudo-inertia from the CoM quantities, independently of the fit's own J
        sigma = 0.5 * np.trace(inertia) * np.eye(3) - inertia + m * np.outer(c, c)
        J = np.block([[sigma, m * c[:, None]], [m * c[None, :], np.array([[m]])]])
        assert np.linalg.eigvalsh(J).min() > 0, name
        assert np.linalg.eigvalsh(inertia).min() > 0, name
        a, b, d = np.linalg.eigvalsh(inertia)
        assert a + b >= d - 1e-12, name  # triangle inequality
    for joint, terms in record["joint_terms"].items():
        assert all(value >= 0 for value in terms.values()), joint
    # it reproduces the data about as well as least squares
    assert np.mean(record["feasible"]["validation_rms"]) < 1.1 * np.mean(record["validation_rms"])


@pytest.mark.slow
def test_identified_urdf_loads_with_the_identified_links(identified, panda):
    pytest.importorskip("cvxpy")
    from adaptive_tracking.model import robots
    from adaptive_tracking.model.dynamics import DynamicRegressor

    record, out = identified
    reloaded = robots.load(str(out / "identified.urdf"), frame=panda.spec.task_frame)
    assert reloaded.coordinates.joint_names == panda.coordinates.joint_names
    regressor = DynamicRegressor(reloaded.model, joint_terms=JointTerms())
    full = np.array(record["feasible"]["full_parameters"]["values"])
    inertias = regressor.full_parameters()[:70]
    np.testing.assert_allclose(inertias, full[:70], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(reloaded.model.damping), [
        record["joint_terms"][j]["viscous"] for j in panda.coordinates.joint_names], rtol=1e-9)


# --------------------------------------------------------------------------- initial estimates


@pytest.mark.slow
def test_initial_estimates_round_trip(identified, panda, tmp_path):
    from adaptive_tracking.identification.initial import initial_dynamic_estimates
    from adaptive_tracking.model.pinocchio_model import PinocchioControlModel
    from adaptive_tracking.scenario import ScenarioConfig, build_scenario

    record, out = identified
    path = out / "identification.json"
    model = PinocchioControlModel(panda, unknown_tool_offset=True, joint_terms=JointTerms())
    least_squares = initial_dynamic_estimates(path, model, prefer="least_squares")
    np.testing.assert_array_equal(least_squares, record["base_parameters"]["values"])
    physical = initial_dynamic_estimates(path, model)
    np.testing.assert_allclose(physical, record["feasible"]["base_parameters"], rtol=1e-9,
                               atol=1e-12)
    scenario = build_scenario(ScenarioConfig(robot="panda", duration=0.05, model_friction=True,
                                             initial_estimates=str(path)))
    # the scenario's model has the controllers' Coulomb width (io.choices), not identify's, so
    # its base parameters are its own regrouping of the same identified links
    np.testing.assert_allclose(
        scenario.theta_d0, initial_dynamic_estimates(path, scenario.control_model), rtol=1e-12)
    assert scenario.meta["initial_estimates"] == str(path)
    # a record of other joints, or of other base parameters, is refused in one line
    other = dict(record, joint_names=record["joint_names"][:-1])
    with pytest.raises(ParameterError, match="identified for joints"):
        initial_dynamic_estimates(other, model)
    with pytest.raises(ParameterError, match="identified for robot 'ur5', the controller's "
                                             "robot is 'panda'"):
        initial_dynamic_estimates(dict(record, robot="ur5"), model)
    rigid = PinocchioControlModel(panda, unknown_tool_offset=True)
    with pytest.raises(ParameterError, match="not the controller's"):
        initial_dynamic_estimates(path, rigid, prefer="least_squares")
    # through the full parameters, a rigid-only control model still gets its base parameters
    np.testing.assert_allclose(initial_dynamic_estimates(path, rigid), rigid.dynamic.E @ np.array(
        record["feasible"]["full_parameters"]["values"])[:70], rtol=1e-9, atol=1e-12)
    assert cli(["run", "panda", "--initial-estimates", str(tmp_path / "absent.json"),
                "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ParameterError, match="not an identification.json"):
        initial_dynamic_estimates(tmp_path / "bad.json", model)


# --------------------------------------------------------------------------- window choice


def test_the_window_is_chosen_without_looking_at_the_validation_part(panda, noisy_log):
    """`--window auto`: cross-validation on the training part only. Changing the held-out
    torques changes no score; the noisiest window (21 ms: q'' carries the differentiated
    encoder noise) scores worse than the chosen one; a window shorter than twice the log's
    largest gap is skipped with the reason."""
    import dataclasses

    from adaptive_tracking.identification.window_choice import choose_window

    noisy = noisy_log["noisy"]
    log = logs.RobotLog("noisy", noisy.t, noisy.q, noisy.dq, noisy.tau, noisy.joint_names)
    choice = choose_window(panda, log, 0.25)
    assert choice.scores[choice.window] == min(choice.scores.values())
    assert choice.scores[0.021] > 1.1 * choice.scores[choice.window]
    held_out = log.t > log.t[0] + 0.75 * (log.t[-1] - log.t[0])
    scrambled = dataclasses.replace(log, tau=np.where(held_out[:, None], 100.0, log.tau))
    assert choose_window(panda, scrambled, 0.25).scores == choice.scores
    # a 25 ms hole in the log: windows of 21 and 41 ms cannot bridge it
    hole = (log.t > 1.0) & (log.t < 1.025)
    gapped = dataclasses.replace(log, t=log.t[~hole], q=log.q[~hole], dq=log.dq[~hole],
                                 tau=log.tau[~hole])
    skipped = choose_window(panda, gapped, 0.25).skipped
    assert set(skipped) == {0.021, 0.041} and "gap" in skipped[0.041]


def test_identify_records_the_window_it_chose(identified):
    record, _ = identified
    preprocessing = record["settings"]["preprocessing"]
    choice = preprocessing["window_choice"]
    assert preprocessing["window_s"] == choice["chosen_s"]
    scored = {c["window_s"]: c["score_rms_n_m"] for c in choice["candidates"]
              if c["score_rms_n_m"] is not None}
    assert min(scored, key=scored.get) == choice["chosen_s"]
    assert record["log"]["window_s"] == pytest.approx(choice["chosen_s"], abs=1.5e-3)
