"""Late and out-of-order readings (``neurotrack.estimation.timing``): the refilter replay
against a FilterPy loop that re-runs its filters from t = 0 at every step, the counts of
late, out-of-order and too-old readings against the draws, and the gate reset."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.control.backstepping import kinematic_command, kinematic_command_rate, shunting_step
from neurotrack.control.torque import torque_law
from neurotrack.control.tracking_error import error_rates, tracking_error, wrap_angle
from neurotrack.estimation.pose_model import input_noise_cov, motion_input
from neurotrack.estimation.timing import (
    ARRIVED,
    B_ARRIVAL,
    B_STAMP,
    B_STATE,
    BUFFER_WIDTH,
    PENDING,
    arrivals,
)
from neurotrack.experiments.benchmark import paired_interval
from neurotrack.experiments.stats import nees_band
from neurotrack.layout import COLUMNS, METRIC_INDEX
from neurotrack.loop import initial_estimate, integrate_step, twist_nees
from neurotrack.lowering import kernel_inputs, reference_draws
from neurotrack.model import saturate_torques
from neurotrack.reference import reference_state
from neurotrack.scenario import ScenarioError
from neurotrack.sensors import JITTER, sensor_reading
from neurotrack.tracker import Tracker

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from filterpy_loop import pose_ukf

COL = {c: i for i, c in enumerate(COLUMNS)}

LATE = {
    "sim.duration": 1.5,
    "sensors.pose_latency": 3,
    "sensors.pose_latency_jitter": 12,
    "sensors.twist_latency": 1,
    "sensors.twist_latency_jitter": 2,
    "sensors.pose_dropout": 0.2,
    "sensors.pose_rate": 20.0,
    "sim.seed": 7,
}
"""Pose readings every 5 steps, 3 to 15 steps late (so often out of order), twist readings
1 to 3 steps late; no gate (FilterPy's filters have none)."""


def _delays(draws, column, sensor):
    u = draws.jitter[:, column]
    return sensor.latency + np.floor(u * (sensor.jitter + 1)).astype(int)


def _refiltered_by_definition(scenario):
    """The closed loop whose filters, at every step k, are run again from t = 0 on the
    torques commanded so far and every reading that has arrived by k, each at its stamp
    (FilterPy's KF and UKF; neurotrack's controller, sensors and plant).

    Returns the pose estimates, shape (T, 3).
    """
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    robot, gains, ref, dist, sim, est, tw, po, accel, z0 = inputs[:10]
    dt, n = sim.dt, sim.n_steps
    pose0, twist0 = initial_estimate(est, draws.initial)
    es = scenario.estimator
    twist_delay, pose_delay = _delays(draws, 0, tw), _delays(draws, 1, po)
    truth = np.empty((1, 5))
    readings: list[tuple[int, int, str, np.ndarray]] = []  # (stamp, arrival, kind, value)
    taus: list[np.ndarray] = []
    q_pose = np.empty((3, 3))
    estimates = np.empty((n + 1, 3))
    z = z0
    for k in range(n + 1):
        truth[0] = z[:5]
        for kind, sensor, col, normal, faults, delay, size in (
            ("twist", tw, 3, draws.twist, draws.twist_faults, twist_delay, 2),
            ("pose", po, 0, draws.pose, draws.pose_faults, pose_delay, 3),
        ):
            out = np.empty(size)
            if k % sensor.period == 0 and sensor_reading(
                truth, 0, col, sensor, normal, faults, k, out
            ):
                readings.append((k, k + int(delay[k]), kind, out))
        kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=2)
        kf.F, kf.H, kf.B, kf.Q, kf.R = np.eye(2), np.eye(2), est.kf_b, est.kf_q, est.kf_r
        kf.x, kf.P = twist0.copy(), est.twist_cov0.copy()
        ukf = pose_ukf(es.alpha, es.beta, es.kappa, dt, est.motion_model)
        ukf.x, ukf.P, ukf.R = pose0.copy(), est.pose_cov0.copy(), est.pose_r
        ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
        known = [r for r in readings if r[1] <= k]
        for m in range(k + 1):
            if m > 0:
                v_in, w_in = kf.x[0], kf.x[1]
                kf.predict(u=taus[m - 1])
                v_in, w_in = motion_input(est.motion_model, v_in, w_in, kf.x)
                input_noise_cov(
                    ukf.x[2], v_in, w_in, dt, est.motion_model, est.pose_q_input, est.pose_q, q_pose
                )
                ukf.Q = q_pose
                ukf.predict(u=(v_in, w_in))
            for kind in ("twist", "pose"):
                for stamp, _, what, value in known:
                    if stamp == m and what == kind:
                        (kf if kind == "twist" else ukf).update(value.copy())
        estimates[k] = ukf.x
        x_d, y_d, th_d, v_d, w_d, vd_dot, wd_dot = reference_state(ref, k * dt)
        e_d, e_l, e_th = tracking_error(ukf.x[0], ukf.x[1], ukf.x[2], x_d, y_d, th_d)
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, z[5], v_d, w_d)
        de = error_rates(e_d, e_l, e_th, kf.x[0], kf.x[1], v_d, w_d)
        vr_dot, wr_dot, _ = kinematic_command_rate(
            gains, e_d, e_l, e_th, *de, z[5], v_d, vd_dot, wd_dot
        )
        tau = saturate_torques(
            *torque_law(v_r, w_r, vr_dot, wr_dot, kf.x[0], kf.x[1], robot, gains.c4, gains.c5),
            robot.torque_limit,
        )
        taus.append(np.array(tau))
        if k == n:
            break
        a_v, a_w = accel * draws.process[k]
        z = integrate_step(
            sim.integrator, k * dt, z, dt, tau[0], tau[1], a_v, a_w, robot, gains, ref, dist, 0
        )
        v_s = shunting_step(z[5], e_d, dt, gains.a1, gains.b1, gains.d1)
        z = (z[0], z[1], wrap_angle(z[2]), z[3], z[4], v_s)
    return estimates


@pytest.mark.parametrize("motion", ["euler", "arc_trapezoid"])
def test_refilter_is_the_filter_rerun_on_every_reading_that_has_arrived(motion):
    """Oracle: at every step the replayed estimate is what filters re-run from t = 0 on the
    readings that have arrived, each at its stamp, give (FilterPy), to 1e-9."""
    overrides = {**LATE, "estimator.lag_handling": "refilter", "estimator.motion_model": motion}
    scenario = load_scenario("report", overrides)
    ours = simulate(scenario).data
    assert ours[:, COL["out_of_order"]].sum() > 0  # the case the replay must get right
    expected = _refiltered_by_definition(scenario)
    got = ours[:, [COL["x_hat"], COL["y_hat"], COL["theta_hat"]]]
    d = got - expected
    d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
    assert np.abs(d).max() < 1e-9


def test_ignore_is_not_the_rerun_filter():
    """The oracle can tell: fusing late readings as current gives other estimates."""
    scenario = load_scenario("report", {**LATE, "estimator.lag_handling": "ignore"})
    ours = simulate(scenario).data[:, COL["x_hat"]]
    assert np.abs(ours - _refiltered_by_definition(scenario)[:, 0]).max() > 1e-4


@pytest.mark.parametrize("preset", ["report", "faults", "figure8"])
def test_without_late_readings_refilter_is_ignore_bit_for_bit(preset):
    base = {"sim.duration": 3.0, "sensors.pose_latency": 0, "sensors.twist_latency": 0}
    a = simulate(load_scenario(preset, {**base, "estimator.lag_handling": "ignore"})).data
    b = simulate(load_scenario(preset, {**base, "estimator.lag_handling": "refilter"})).data
    np.testing.assert_array_equal(a, b)
    assert a[:, COL["late"]].sum() == 0


@pytest.mark.parametrize("lag", ["ignore", "refilter"])
def test_late_and_out_of_order_counts_follow_the_draws(lag):
    """The counts against an independent computation from the stamps and delays: a reading
    is late if its delay is > 0, out of order if a reading of its sensor with a later stamp
    arrived at an earlier step (or the same step, fused first by stamp order)."""
    scenario = load_scenario("report", {**LATE, "estimator.lag_handling": lag})
    data = simulate(scenario).data
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    n = inputs.sim.n_steps
    expect = {"arrived": 0, "late": 0, "out_of_order": 0}
    for column, sensor, faults in (
        (0, inputs.twist_sensor, draws.twist_faults),
        (1, inputs.pose_sensor, draws.pose_faults),
    ):
        delay = _delays(draws, column, sensor)
        taken = [j for j in range(0, n + 1, sensor.period) if faults[j, 0] >= sensor.dropout]
        come = sorted((j + delay[j], j) for j in taken if j + delay[j] <= n)
        latest = -1
        for _, j in come:
            expect["arrived"] += 1
            expect["late"] += int(delay[j] > 0)
            if j < latest:
                expect["out_of_order"] += 1
            latest = max(latest, j)
    for name, value in expect.items():
        assert data[:, COL[name]].sum() == value, name
    assert expect["out_of_order"] > 0
    assert data[:, COL["too_old"]].sum() == 0


def test_readings_older_than_the_history_are_dropped_and_counted():
    history = 0.08  # 8 steps: pose readings 9 … 15 steps late are too old
    scenario = load_scenario(
        "report", {**LATE, "estimator.lag_handling": "refilter", "estimator.history": history}
    )
    data = simulate(scenario).data
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    delay = _delays(draws, 1, inputs.pose_sensor)
    n, po = inputs.sim.n_steps, inputs.pose_sensor
    taken = [j for j in range(0, n + 1, po.period) if draws.pose_faults[j, 0] >= po.dropout]
    old = sum(1 for j in taken if j + delay[j] <= n and delay[j] > 8)
    assert old > 0
    assert data[:, COL["too_old"]].sum() == old
    # A dropped reading is not fused: its NIS is not logged.
    dropped = data[:, COL["too_old"]] > 0
    fused_pose = np.isfinite(data[:, COL["nis"]])
    assert not np.any(dropped & fused_pose & (data[:, COL["arrived"]] == data[:, COL["too_old"]]))


def test_refilter_needs_a_history_as_long_as_the_latency():
    with pytest.raises(ScenarioError, match=r"estimator.history: with refilter, history/dt = 2"):
        load_scenario(
            "faults",
            {
                "estimator.lag_handling": "refilter",
                "estimator.history": 0.02,
                "sensors.pose_latency": 5,
            },
        )
    with pytest.raises(ScenarioError, match=r"estimator.history: history/dt = 200,000 steps"):
        load_scenario("report", {"estimator.history": 20.0, "sim.dt": 1e-4, "sim.duration": 1.0})
    message = r"sensors.pose_latency: must be < the number of steps of the run \(3,000\) with"
    with pytest.raises(ScenarioError, match=message):
        load_scenario("report", {"sensors.pose_latency": 2000, "sensors.pose_latency_jitter": 1000})


def _readings_with_stamps(scenario, data):
    """Every reading of a run with its stamp and arrival step, from the draws and the true
    states the log holds: [(arrival, kind, stamp, value)], in the order the loop fuses."""
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    n = inputs.sim.n_steps
    truth = np.empty((1, 5))
    out = []
    sensors = (
        ("twist", inputs.twist_sensor, 3, draws.twist, draws.twist_faults, 0, 2),
        ("pose", inputs.pose_sensor, 0, draws.pose, draws.pose_faults, 1, 3),
    )
    for kind, sensor, col, normal, faults, column, size in sensors:
        delay = _delays(draws, column, sensor)
        for j in range(0, n + 1, sensor.period):
            truth[0] = data[j, [COL[c] for c in ("x", "y", "theta", "v", "omega")]]
            value = np.empty(size)
            if (
                sensor_reading(truth, 0, col, sensor, normal, faults, j, value)
                and j + delay[j] <= n
            ):
                out.append((j + int(delay[j]), kind, j, value))
    order = {"twist": 0, "pose": 1}
    return sorted(out, key=lambda r: (r[0], order[r[1]], r[2]))


@pytest.mark.parametrize("lag", ["ignore", "refilter"])
def test_the_tracker_fed_late_readings_at_their_stamps_is_the_loop(lag):
    """Bit for bit: the Tracker given each reading when it arrives, stamped with the time it
    was taken, replays (or, with ignore, refuses the late ones) as the loop does.  With
    ignore the loop fuses a late reading as current; the tracker is then fed it as current."""
    scenario = load_scenario("report", {**LATE, "estimator.lag_handling": lag})
    data = simulate(scenario).data
    dt, n = scenario.sim.dt, scenario.n_steps
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    pose0, twist0 = initial_estimate(inputs.est, draws.initial)
    tracker = Tracker(scenario, pose0=pose0, twist0=twist0)
    readings = _readings_with_stamps(scenario, data)
    cols = [COL[c] for c in ("x_hat", "y_hat", "theta_hat", "v_hat", "omega_hat")]
    i = 0
    for k in range(n + 1):
        while i < len(readings) and readings[i][0] == k:
            _, kind, stamp, value = readings[i]
            t = (stamp if lag == "refilter" else k) * dt
            (tracker.feed_twist if kind == "twist" else tracker.feed_pose)(t, value)
            i += 1
        command = tracker.command(k * dt)
        e = tracker.estimate()
        got = np.array([e.x, e.y, e.theta, e.v, e.omega])
        np.testing.assert_array_equal(got, data[k, cols], err_msg=f"step {k}")
        assert (command.v, command.omega) == (data[k, COL["v_cmd"]], data[k, COL["omega_cmd"]])
    assert tracker.rejected == data[:, COL["rejected"]].sum()


def test_the_tracker_refuses_a_reading_older_than_its_history():
    scenario = load_scenario(
        "report", {"estimator.lag_handling": "refilter", "estimator.history": 0.05}
    )
    tracker = Tracker(scenario)
    tracker.command(0.2)
    before = tracker.estimate()
    assert tracker.feed_pose(0.14, [0.5, 0.2, 0.1]) is False  # 6 steps back: too old
    assert tracker.stale == 1 and tracker.estimate() == before
    assert tracker.feed_pose(0.16, [1.6, -0.4, 0.1]) is True  # 4 steps back: replayed
    assert tracker.estimate() != before


def test_jitter_needs_the_noise_on_and_leaves_other_draws_alone():
    """Jitter draws come from their own stream: turning it on changes no other draw, and
    with noise.enabled = false there is none."""
    base = {"sim.duration": 1.0, "sensors.pose_latency": 2}
    plain = reference_draws(load_scenario("report", base))
    jittered = reference_draws(load_scenario("report", {**base, "sensors.pose_latency_jitter": 3}))
    for name in ("process", "twist", "pose", "twist_faults", "pose_faults", "initial"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(jittered, name))
    assert plain.jitter.shape == (0, 2) and jittered.jitter.shape == (101, 2)
    seed = load_scenario("report", base).sim.seed
    stream = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(JITTER, 0)))
    np.testing.assert_array_equal(jittered.jitter, stream.random((101, 2)))
    off = load_scenario(
        "report", {**base, "sensors.pose_latency_jitter": 3, "noise.enabled": False}
    )
    inputs, _ = kernel_inputs(off)
    assert inputs.pose_sensor.jitter == 0 and inputs.pose_sensor.latency == 2


def _twist_lockout():
    """faults, seed 6: the initial twist estimate and a 10 σ outlier at t = 0 agree, the KF
    takes the outlier, collapses its covariance, and its gate rejects every good reading."""
    return {"sim.seed": 6, "sim.duration": 5.0}


def test_a_gate_can_lock_a_filter_out_and_the_gate_reset_lets_it_back():
    no_reset = {**_twist_lockout(), "estimator.gate_reset": None}
    locked = simulate(load_scenario("faults", no_reset)).data
    fixed = simulate(load_scenario("faults", {**_twist_lockout(), "estimator.gate_reset": 5})).data
    v, v_hat = COL["v"], COL["v_hat"]
    late = locked[:, COL["t"]] >= 1.0
    # Locked out: every twist reading after the first few is rejected, the error stays.
    assert locked[late, COL["rejected"]].sum() >= late.sum()
    assert np.abs(locked[late, v] - locked[late, v_hat]).mean() > 0.1
    # With the reset: after 5 rejections in a row the filter takes a reading again.
    first = int(np.argmax(fixed[:, COL["rejected"]] > 0))
    assert fixed[first : first + 4, COL["rejected"]].sum() >= 4
    assert np.abs(fixed[late, v] - fixed[late, v_hat]).mean() < 0.02
    assert fixed[late, COL["rejected"]].sum() < 0.05 * late.sum()


def test_the_gate_reset_needs_that_many_rejections_in_a_row():
    """Counting: every twist reading is a 50 σ outlier, so the gate rejects most of them;
    with a reset after 4 no run of rejections is longer than 3, and the reading after a run
    of 3 is fused although its NIS is above the gate (forced), while one above the gate
    after a shorter run is rejected."""
    overrides = {
        "sim.duration": 1.0,
        "estimator.gate_probability": 0.999,
        "sensors.twist_outlier_probability": 1.0,
        "sensors.twist_outlier_size": 50.0,
        "sensors.pose_rate": 0.5,  # one pose reading, at t = 0 (accepted): the rest is twist
    }
    gate = kernel_inputs(load_scenario("report", overrides))[0].est.gate_twist
    locked = simulate(load_scenario("report", overrides)).data[1:, COL["rejected"]]
    assert locked.all()  # no reset: the KF never takes a reading again
    scenario = load_scenario("report", {**overrides, "estimator.gate_reset": 4})
    data = simulate(scenario).data
    assert np.isfinite(data[0, COL["nis"]]) and data[0, COL["nis"]] < 5.0  # the pose reading
    rejected, nis = data[:, COL["rejected"]], data[:, COL["nis_twist"]]
    runs = [len(r) for r in "".join("1" if x else "0" for x in rejected).split("0") if r]
    assert max(runs) == 3 and runs.count(3) >= 5
    run = 0  # rejections in a row before reading i
    forced = 0
    for i in range(len(rejected)):
        if nis[i] > gate:
            # Above the gate: rejected unless it ends a run of 3, which forces it in.
            assert rejected[i] == (0.0 if run == 3 else 1.0), i
            forced += run == 3
        run = run + 1 if rejected[i] else 0
    assert forced >= 5


def _nees_rows(scenario, seeds):
    """The 100-run average pose NEES by row, its band, the times and the runs' RMSE."""
    batch = simulate_batch(scenario, seeds=seeds, keep_every=1)
    mean, lo, hi, _ = nees_band(batch.nees, 0.95)
    t = np.arange(mean.size) * scenario.sim.dt
    return t, mean, lo, hi, batch.metrics[:, METRIC_INDEX["position_rmse"]]


def test_on_faults_refilter_is_consistent_from_one_second_and_tracks_better():
    """Issue 15's test: faults (pose readings 2 steps late), 100 seeds, with the start-up
    unbiased pose model.  Refiltered, the average NEES from t = 1 s is in its band on average
    and in 90 % of the rows, and never above it after 1.5 s; fused as current it is above the
    band throughout; the position RMSE is lower refiltered, the paired 95 % interval below 0."""
    seeds = np.arange(100)
    model = {"estimator.motion_model": "arc_trapezoid"}
    t, mean, lo, hi, rmse = _nees_rows(load_scenario("faults", model), seeds)
    late = t >= 1.0
    assert lo[late].max() <= mean[late].mean() <= hi[late].min()
    assert np.mean((mean[late] >= lo[late]) & (mean[late] <= hi[late])) >= 0.9
    assert not np.any(mean[t >= 1.5] > hi[t >= 1.5])
    ignore = load_scenario("faults", {**model, "estimator.lag_handling": "ignore"})
    t, mean_i, lo, hi, rmse_i = _nees_rows(ignore, seeds)
    assert np.all(mean_i[late] > hi[late])
    assert paired_interval(rmse, rmse_i).high < 0.0


def test_on_report_the_arc_trapezoid_is_consistent_over_the_first_five_seconds():
    """Issue 15's test: report, 100 seeds, t < 5 s: with arc_trapezoid the average NEES is in
    its band on average and in 90 % of the rows; the report's Euler model (43) is above it in
    most rows (its chord error and the twist held over the step bias it)."""
    seeds = np.arange(100)
    for model, inside in (("arc_trapezoid", True), ("euler", False)):
        scenario = load_scenario("report", {"estimator.motion_model": model})
        t, mean, lo, hi, _ = _nees_rows(scenario, seeds)
        first = t < 5.0
        share = np.mean((mean[first] >= lo[first]) & (mean[first] <= hi[first]))
        if inside:
            assert lo[first].max() <= mean[first].mean() <= hi[first].min()
            assert share >= 0.9
        else:
            assert share < 0.6 and np.mean(mean[first] > hi[first]) > 0.4


@settings(max_examples=200)
@given(
    e=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    a=st.floats(-3, 3),
    b=st.floats(-3, 3),
    c=st.floats(1e-3, 3),
)
def test_twist_nees_is_the_quadratic_form_of_the_inverse(e, a, b, c):
    """Oracle: eᵀ P⁻¹ e by numpy's solve, for P = L Lᵀ + c I positive definite."""
    lower = np.array([[a, 0.0], [b, a]])
    cov = lower @ lower.T + c * np.eye(2)
    mean = np.array([0.3, -0.2])
    err = np.array(e)
    expected = err @ np.linalg.solve(cov, err)
    got = twist_nees(mean[0] + err[0], mean[1] + err[1], mean, cov)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert math.isnan(twist_nees(0.0, 0.0, mean, np.array([[1.0, 2.0], [2.0, 1.0]])))


def test_the_timing_metrics_are_the_shares_of_the_readings():
    scenario = load_scenario("report", {**LATE, "estimator.lag_handling": "refilter"})
    result = simulate(scenario)
    data, m = result.data, result.metrics()
    arrived = data[:, COL["arrived"]].sum()
    assert arrived > 0
    assert m["late_share"] == pytest.approx(data[:, COL["late"]].sum() / arrived, rel=1e-15)
    assert m["out_of_order_share"] == pytest.approx(
        data[:, COL["out_of_order"]].sum() / arrived, rel=1e-15
    )
    assert 0.0 < m["out_of_order_share"] < m["late_share"] <= 1.0
    assert m["too_old_readings"] == 0
    assert m["twist_nees_mean"] == pytest.approx(np.nanmean(data[:, COL["nees_twist"]]), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    period=st.integers(1, 4),
    max_delay=st.integers(0, 6),
    extra_rows=st.integers(0, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_arrivals_are_the_pending_readings_due_now_in_stamp_order(
    period, max_delay, extra_rows, seed
):
    """``arrivals`` (with its shortcut for a sensor without delay) against a scan of the
    whole buffer: every pending reading whose arrival step is k, by stamp, and no other."""
    rng = np.random.default_rng(seed)
    rows = max_delay + 1 + extra_rows  # a ring at least as long as a reading waits
    buf = np.zeros((rows, BUFFER_WIDTH))
    stamps = np.zeros(max_delay // period + 1, dtype=np.int64)
    for k in range(40):
        if k % period == 0:
            row = buf[k % rows]
            row[B_STAMP], row[B_ARRIVAL] = k, k + rng.integers(0, max_delay + 1)
            row[B_STATE] = PENDING
        due = sorted(int(r[B_STAMP]) for r in buf if r[B_STATE] == PENDING and r[B_ARRIVAL] == k)
        n = arrivals(buf, k, period, max_delay, stamps)
        assert list(stamps[:n]) == due
        for j in due:
            buf[j % rows, B_STATE] = ARRIVED
