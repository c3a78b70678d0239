"""Wheel encoders + a gyro as the twist sensor (issue 15, item 2), and its KF on [v, ω, b_g]."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from neurotrack import simulate
from neurotrack.batch import simulate_batch
from neurotrack.errors import InputError
from neurotrack.estimation.wheel_kf import (
    encoder_to_end,
    linear_update,
    wheel_kf_predict,
    wheel_measurement,
)
from neurotrack.layout import COLUMN_INDEX, METRIC_NAMES
from neurotrack.loop import initial_estimate
from neurotrack.lowering import kernel_inputs, reference_draws
from neurotrack.replay import Series, replay
from neurotrack.scenario import ScenarioError, load_scenario
from neurotrack.sensors import draw_noise, noise_generators
from neurotrack.tracker import Tracker
from neurotrack.wheel_sensors import (
    ENCODERS_GYRO,
    WHEEL_STATE,
    wheel_faults,
    wheels_advance,
    wheels_read,
    wheels_start,
)

RNG_SEED = 20261218


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.standard_normal((n, n))
    return a @ a.T + 0.1 * np.eye(n)


# --- the KF against FilterPy -----------------------------------------------------------------


@pytest.mark.parametrize("case", range(20))
def test_update_matches_filterpy(case):
    # The oracle: FilterPy's KalmanFilter.update with the same H, R, P (its covariance update
    # is the Joseph form too).
    rng = np.random.default_rng(RNG_SEED + case)
    r_w, l_w = 0.033, 0.08
    x = rng.standard_normal(3) * [0.2, 0.5, 0.01]
    p = _spd(rng, 3) * 1e-3
    h, r = np.empty((3, 3)), np.empty((3, 3))
    wheel_measurement(x, r_w, l_w, 1e-3, 2e-4, 1e-4 * case, 2e-6, h, r)
    z = h @ x + rng.standard_normal(3) * np.sqrt(np.diag(r))
    x_out, p_out = np.empty(3), np.empty((3, 3))
    nis, ok = linear_update(x, p, z, h, r, math.inf, x_out, p_out, np.empty((6, 3, 3)))
    kf = KalmanFilter(dim_x=3, dim_z=3)
    kf.x, kf.P, kf.H, kf.R = x.copy(), p.copy(), h.copy(), r.copy()
    kf.update(z)
    assert ok
    np.testing.assert_allclose(x_out, kf.x, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(p_out, kf.P, rtol=1e-9, atol=1e-16)
    assert nis == pytest.approx(float(kf.y @ np.linalg.solve(kf.S, kf.y)), rel=1e-9)


def test_update_gate_rejects_and_keeps_the_prior():
    rng = np.random.default_rng(RNG_SEED)
    x, p = np.array([0.1, 0.2, 0.0]), _spd(rng, 3) * 1e-4
    h, r = np.empty((3, 3)), np.empty((3, 3))
    wheel_measurement(x, 0.033, 0.08, 1e-3, 0.0, 0.0, 2e-6, h, r)
    z = h @ x + 1.0  # far outside
    x_out, p_out = np.empty(3), np.empty((3, 3))
    nis, ok = linear_update(x, p, z, h, r, chi2.ppf(0.99, 3), x_out, p_out, np.empty((6, 3, 3)))
    assert not ok and nis > chi2.ppf(0.99, 3)
    np.testing.assert_array_equal(x_out, x)
    np.testing.assert_array_equal(p_out, p)


def test_predict_matches_filterpy():
    rng = np.random.default_rng(RNG_SEED)
    x, p = rng.standard_normal(3), _spd(rng, 3)
    b, u = rng.standard_normal((2, 2)), rng.standard_normal(2)
    q, q_bias = _spd(rng, 2) * 1e-3, 3e-7
    x_out, p_out = x.copy(), p.copy()
    wheel_kf_predict(x_out, p_out, b, u, q, q_bias, x_out, p_out)  # aliased, as in the loop
    kf = KalmanFilter(dim_x=3, dim_z=3, dim_u=2)
    kf.x, kf.P, kf.F = x.copy(), p.copy(), np.eye(3)
    kf.B = np.vstack([b, np.zeros((1, 2))])
    kf.Q = np.zeros((3, 3))
    kf.Q[:2, :2], kf.Q[2, 2] = q, q_bias
    kf.predict(u=u)
    np.testing.assert_allclose(x_out, kf.x, rtol=1e-12)
    np.testing.assert_allclose(p_out, kf.P, rtol=1e-12)


def test_measurement_model_rows():
    # H maps [v, ω, b] to the wheel speeds and the gyro: a robot turning in place at ω
    # spins its wheels at ±lω/r, and the gyro reads ω + b.
    h, r = np.empty((3, 3)), np.empty((3, 3))
    x = np.array([0.0, 1.5, 0.02])
    wheel_measurement(x, 0.033, 0.08, 1e-3, 1e-4, 0.01**2, 2e-6, h, r)
    np.testing.assert_allclose(h @ x, [0.08 * 1.5 / 0.033, -0.08 * 1.5 / 0.033, 1.52])
    slip = 0.01**2 * (0.08 * 1.5 / 0.033) ** 2
    np.testing.assert_allclose(np.diag(r), [1e-3 + slip, 1e-3 + slip, 2e-6])
    assert r[0, 1] == r[1, 0] == 1e-4


def test_encoder_to_end_adds_half_a_period_of_the_torque_acceleration():
    b = np.array([[0.3, 0.3], [0.6, -0.6]])  # B Δt
    dt, period = 0.01, 0.02
    z = np.array([1.0, 2.0, 0.5])
    out = np.empty(3)
    encoder_to_end(z, b, np.array([0.1, 0.1]), dt, period, 0.033, 0.08, out)
    a_v = 0.06 / dt  # both torques push forward: no turning
    expected = 1.0 + 0.5 * period * a_v / 0.033
    np.testing.assert_allclose(out, [expected, 2.0 + expected - 1.0, 0.5])


# --- the sensor model ------------------------------------------------------------------------


def _sensor(ticks=4096, read_time=0.02, period=2, slip=0.0, gyro_std=0.0, walk=0.0, bias0=0.0):
    """A WheelSensor record as lowering builds it, from the preset with these settings."""
    sc = load_scenario(
        "encoders",
        {
            "sensors.encoder_ticks": ticks,
            "sensors.twist_rate": 1.0 / read_time,
            "sim.dt": read_time / period,
            "sensors.wheel_slip_std": slip,
            "sensors.gyro_noise_density": gyro_std * math.sqrt(read_time),
            "sensors.gyro_bias_walk": walk,
            "sensors.gyro_bias_std": bias0,
        },
    )
    inputs, _ = kernel_inputs(sc, draw=False)
    assert inputs.wheels.kind == ENCODERS_GYRO
    return inputs.wheels


@settings(max_examples=40, deadline=None)
@given(
    ticks=st.integers(16, 100_000),
    speed=st.floats(-30.0, 30.0),
    phase=st.floats(0.0, 0.999),
    period=st.integers(1, 5),
)
def test_encoder_reading_error_is_below_one_tick_per_period(ticks, speed, phase, period):
    # A wheel turning at a constant speed: every reading is the difference of two floors of
    # the angle, so it is off the true mean speed by less than one tick over the period.
    dt = 0.01
    sensor = _sensor(ticks=ticks, read_time=period * dt, period=period)
    r, l = sensor.radius, sensor.half_track
    v, w = speed * r, 0.0  # both wheels at `speed` rad/s
    state = np.zeros(WHEEL_STATE)
    wheels_start(state, v, w, 0.0, np.array([phase, phase]), sensor)
    out = np.empty(3)
    sums = 0.0
    n = 60
    for j in range(n * period + 1):
        if j > 0:
            wheels_advance(state, v, w, dt, 0.0, sensor)
        if j % period == 0:
            if wheels_read(state, w, (0.0, 0.0), 0.0, j == 0, sensor, out):
                assert abs(out[0] - speed) < sensor.resolution / sensor.read_time
                sums += out[0] * sensor.read_time
    # The readings telescope: their integral is within one tick of the angle turned.
    assert abs(sums - speed * n * period * dt) < sensor.resolution + 1e-9
    assert r > 0 and l > 0


def test_encoder_quantisation_error_averages_out():
    # Over many readings at random speeds and phases the quantisation error has mean 0 and
    # the variance the filter assumes, 2Δ²/12/T² (difference of two uniform errors).
    rng = np.random.default_rng(RNG_SEED)
    sensor = _sensor(ticks=1024, read_time=0.02, period=2)
    errors = []
    for _ in range(400):
        speed = rng.uniform(-20, 20)
        state = np.zeros(WHEEL_STATE)
        wheels_start(state, speed * sensor.radius, 0.0, 0.0, rng.random(2), sensor)
        out = np.empty(3)
        for j in range(7):
            if j > 0:
                wheels_advance(state, speed * sensor.radius, 0.0, 0.01, 0.0, sensor)
            if j % 2 == 0 and wheels_read(state, 0.0, (0.0, 0.0), 0.0, j == 0, sensor, out):
                errors.append(out[0] - speed)
    e = np.array(errors)
    sd = math.sqrt(sensor.quant_var)
    # 1200 readings, correlated by pairs (a shared floor): 4 standard errors of a mean of
    # 600 independent ones is 0.16 sd; the variance to ±15 % (its relative standard error
    # with 600 independent readings is 5.8 %).
    assert abs(e.mean()) < 0.16 * sd
    assert e.var() == pytest.approx(sensor.quant_var, rel=0.15)


def test_slip_scales_the_counted_rotation():
    sensor = _sensor(slip=0.05)
    speed = 10.0
    state = np.zeros(WHEEL_STATE)
    wheels_start(state, speed * sensor.radius, 0.0, 0.0, np.zeros(2), sensor)
    out = np.empty(3)
    wheels_read(state, 0.0, (0.0, 0.0), 0.0, True, sensor, out)
    for _ in range(2):
        wheels_advance(state, speed * sensor.radius, 0.0, 0.01, 0.0, sensor)
    wheels_read(state, 0.0, (2.0, -1.0), 0.0, False, sensor, out)  # +2σ, -1σ of slip
    tick = sensor.resolution / sensor.read_time
    assert abs(out[0] - speed * 1.10) < tick
    assert abs(out[1] - speed * 0.95) < tick


def test_gyro_bias_random_walk_variance_grows_linearly():
    # b_k - b_0 is a sum of k independent steps of std σ_b √dt: Var = σ_b² k dt.  4000
    # walks: the sample variance's relative standard error is √(2/4000) = 2.2 %; ±12 % is
    # more than 5 of them (and the three times checked share their walks).
    walk, dt = 2e-3, 0.01
    sensor = _sensor(walk=walk, read_time=2 * dt, period=2)
    rng = np.random.default_rng(RNG_SEED)
    n, steps = 4000, 300
    draws = rng.standard_normal((n, steps))
    ends = {50: [], 150: [], 300: []}
    state = np.zeros(WHEEL_STATE)
    for i in range(n):
        wheels_start(state, 0.0, 0.0, 0.0, np.zeros(2), sensor)
        for k in range(steps):
            wheels_advance(state, 0.0, 0.0, dt, draws[i, k], sensor)
            if k + 1 in ends:
                ends[k + 1].append(state[8])
    for k, values in ends.items():
        assert np.var(values) == pytest.approx(walk**2 * k * dt, rel=0.12)


def test_gyro_reads_rate_plus_bias_plus_noise():
    sensor = _sensor(gyro_std=0.003, bias0=0.02)
    state = np.zeros(WHEEL_STATE)
    wheels_start(state, 0.0, 0.4, 1.5, np.zeros(2), sensor)  # bias0 draw: +1.5σ
    out = np.empty(3)
    wheels_read(state, 0.4, (0.0, 0.0), -2.0, False, sensor, out)
    assert out[2] == pytest.approx(0.4 + 1.5 * 0.02 - 2.0 * 0.003, rel=1e-12)


# --- in the loop -----------------------------------------------------------------------------


def _hash(data: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(data[:, :46]).tobytes()).hexdigest()[:16]


def test_default_twist_sensor_is_unchanged():
    # The first 46 columns (those of main before this sensor) of the report run, hashed on
    # main before the change: the [v, ω] sensor's draws and filter are untouched.
    assert _hash(simulate(load_scenario("report")).data) == "9ca6b0ea22b65434"


def test_encoder_settings_do_not_touch_the_twist_sensor():
    a = simulate(load_scenario("report", {"sim.duration": 3.0})).data
    b = simulate(
        load_scenario(
            "report",
            {
                "sim.duration": 3.0,
                "sensors.encoder_ticks": 17,
                "sensors.wheel_slip_std": 0.3,
                "sensors.gyro_bias_walk": 1.0,
            },
        )
    ).data
    np.testing.assert_array_equal(a, b)
    assert np.isnan(a[:, COLUMN_INDEX["gyro_bias_hat"]]).all()


def test_the_old_streams_draw_what_they_drew():
    # The first six blocks are those of the six original streams, whatever was added.
    draws = draw_noise(noise_generators(7), 50)
    process = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(0, 0)))
    np.testing.assert_array_equal(draws.process, process.standard_normal((50, 2)))
    initial = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3, 0)))
    np.testing.assert_array_equal(draws.initial, initial.standard_normal(5))


def test_logged_twist_reading_is_the_encoders_mean_speed_moved_to_the_end():
    # Without slip, z_v is r(ω̃_R + ω̃_L)/2 moved to the period's end: the trapezoid mean
    # of the true v over the reading period, plus v̇ T/2 with v̇ = (τ_R + τ_L)/(m r) from the
    # torque over the step before, to within one tick per period on each wheel.
    sc = load_scenario("encoders", {"sim.duration": 5.0, "sensors.wheel_slip_std": 0.0})
    d = simulate(sc).data
    period = sc.twist_period_steps
    read_time = period * sc.sim.dt
    v = d[:, COLUMN_INDEX["v"]]
    z_v = d[:, COLUMN_INDEX["z_v"]]
    torque = d[:, COLUMN_INDEX["tau_r"]] + d[:, COLUMN_INDEX["tau_l"]]
    rows = np.flatnonzero(np.isfinite(z_v))
    assert rows[0] == period and np.all(rows % period == 0)
    tick = 2 * math.pi / sc.sensors.encoder_ticks / read_time
    r, m = sc.robot.wheel_radius, sc.robot.mass
    for k in rows:
        mean = np.mean(0.5 * (v[k - period : k] + v[k - period + 1 : k + 1]))
        moved = mean + torque[k - 1] / (m * r) * read_time / 2
        assert abs(z_v[k] - moved) < r * tick


def _band_window_means(nees: np.ndarray, dof: int, t: np.ndarray, start: float):
    mean = nees.mean(axis=0)
    n = nees.shape[0]
    lo, hi = chi2.ppf([0.025, 0.975], dof * n) / n
    window = t >= start
    return float(mean[window].mean()), lo, hi


def test_preset_filters_are_consistent_and_the_law_tracks():
    # 100 runs of the encoders preset: after a 1 s start-up the average NEES of the KF's
    # [v, ω] (2 dof) and of the UKF's pose (3 dof), averaged over t in [1, 30) s, lie in
    # the 95 % band of a 100-run average.
    sc = load_scenario("encoders")
    twist, pose = [], []
    for seed in range(100):
        d = simulate(load_scenario("encoders", {"sim.seed": seed})).data
        twist.append(d[:, COLUMN_INDEX["nees_twist"]])
        pose.append(d[:, COLUMN_INDEX["nees"]])
    t = np.arange(len(twist[0])) * sc.sim.dt
    for values, dof in ((twist, 2), (pose, 3)):
        arr = np.array(values)
        assert np.isfinite(arr[:, 1:]).all()
        mean, lo, hi = _band_window_means(arr[:, 1:], dof, t[1:], 1.0)
        assert lo <= mean <= hi, (dof, mean, lo, hi)
    # The law tracks: the bioinspired law's position RMSE on the estimate is within 10 %
    # of its RMSE on the true state (the oracle estimator), averaged over the same seeds:
    # the start-up transient sets the RMSE, and a consistent estimate of mm accuracy adds
    # little to it.
    j = METRIC_NAMES.index("position_rmse")
    filtered = simulate_batch(sc, seeds=np.arange(100)).metrics[:, j]
    oracle = simulate_batch(
        load_scenario("encoders", {"estimator.kind": "oracle"}), seeds=np.arange(100)
    ).metrics[:, j]
    assert sc.controller.kind == "bioinspired"
    assert filtered.mean() < 1.1 * oracle.mean()


def test_batch_runs_are_the_single_runs():
    sc = load_scenario("encoders", {"sim.duration": 3.0})
    b = simulate_batch(sc, seeds=np.array([0, 5]), keep_every=1)
    for i, seed in enumerate((0, 5)):
        d = simulate(load_scenario("encoders", {"sim.duration": 3.0, "sim.seed": seed})).data
        np.testing.assert_array_equal(b.nees[i], d[:, COLUMN_INDEX["nees"]])


def test_noise_off_keeps_the_quantisation_only():
    sc = load_scenario("encoders", {"noise.enabled": False, "sim.duration": 2.0})
    d = simulate(sc).data
    z_v = d[:, COLUMN_INDEX["z_v"]]
    v = d[:, COLUMN_INDEX["v"]]
    finite = np.isfinite(z_v)
    tick = 2 * math.pi / sc.sensors.encoder_ticks / (sc.twist_period_steps * sc.sim.dt)
    assert finite.sum() > 50
    # Quantised, so not the truth, but within a tick plus the lag of the mean speed.
    assert np.all(np.abs(z_v[finite] - v[finite]) < sc.robot.wheel_radius * tick + 0.01)


# --- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("sensors.twist_kind", "lidar", 'must be one of "twist", "encoders_gyro"'),
        ("sensors.encoder_ticks", 0, "must be in [1, 1e+09] (got 0)"),
        ("sensors.encoder_ticks", 2.5, "expected an integer"),
        ("sensors.wheel_slip_std", 1.5, "must be in [0, 1] (got 1.5)"),
        ("sensors.gyro_noise_density", -1.0, "must be in [0, 1e+06]"),
        ("sensors.gyro_bias_walk", -1e-3, "must be in [0, 1e+06]"),
        ("sensors.gyro_bias_std", math.inf, "must be a finite number"),
    ],
)
def test_bad_values_are_refused_with_the_key(key, value, message):
    with pytest.raises(ScenarioError) as info:
        load_scenario("encoders", {key: value})
    assert f"  {key}: {message}" in str(info.value)


def test_kf_r_with_encoders_is_refused():
    with pytest.raises(ScenarioError) as info:
        load_scenario("encoders", {"estimator.kf_r": [[1e-4, 0.0], [0.0, 1e-4]]})
    assert "estimator.kf_r" in str(info.value) and "unset estimator.kf_r" in str(info.value)


def test_kf_drag_with_encoders_is_refused():
    with pytest.raises(ScenarioError) as info:
        load_scenario("encoders", {"estimator.kf_drag": [[0.5, 0.0], [0.0, 0.5]]})
    assert "estimator.kf_drag: the KF on [v, ω, b_g]" in str(info.value)


def _wheel_readings(scenario, log):
    """The loop's raw wheel readings by step, rebuilt from the logged truth and the draws."""
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    w = inputs.wheels
    v, om = log[:, COLUMN_INDEX["v"]], log[:, COLUMN_INDEX["omega"]]
    state = np.zeros(WHEEL_STATE)
    wheels_start(state, v[0], om[0], draws.bias0[0], draws.wheel_phase, w)
    readings = {}
    for k in range(log.shape[0]):
        if k > 0:
            wheels_advance(state, v[k], om[k], scenario.sim.dt, draws.bias_walk[k - 1, 0], w)
        if k % w.period == 0:
            z = np.empty(3)
            slip = (draws.wheel[k, 0], draws.wheel[k, 1])
            if wheels_read(state, om[k], slip, draws.wheel[k, 2], k == 0, w, z) and (
                wheel_faults(w, draws.wheel_faults, k, z)
            ):
                readings[k] = z
    return inputs, draws, readings


@pytest.mark.parametrize(
    "overrides",
    [{}, {"sensors.twist_outlier_probability": 0.05, "sensors.twist_dropout": 0.1}],
    ids=["clean", "faults"],
)
def test_tracker_fed_the_wheel_readings_reproduces_the_run(overrides):
    # The Tracker given the raw encoder + gyro readings (rebuilt from the truth and the
    # sensor's draws) and the pose readings of a run gives that run's estimates bit for bit:
    # it moves the readings to the period's end with the same torque as the loop's sensor.
    sc = load_scenario(
        "encoders", {"sim.duration": 4.0, "estimator.gate_probability": 0.999, **overrides}
    )
    log = simulate(sc).data
    inputs, draws, readings = _wheel_readings(sc, log)
    pose0, twist0 = initial_estimate(inputs.est, draws.initial)
    tracker = Tracker(sc, pose0=pose0, twist0=twist0)
    dt = sc.sim.dt
    estimates = []
    pose_cols = [COLUMN_INDEX[c] for c in ("z_x", "z_y", "z_theta")]
    for k in range(log.shape[0]):
        if k in readings:
            tracker.feed_wheels(k * dt, readings[k])
        pose = log[k, pose_cols]
        if not np.isnan(pose[0]):
            tracker.feed_pose(k * dt, pose)
        tracker.command(k * dt)
        estimates.append(tuple(tracker.estimate()))
    cols = [COLUMN_INDEX[c] for c in ("x_hat", "y_hat", "theta_hat", "v_hat", "omega_hat")]
    np.testing.assert_array_equal(np.array(estimates), log[:, cols])
    assert tracker.twist_cov.shape == (3, 3)
    assert tracker.rejected == np.nansum(log[:, COLUMN_INDEX["rejected"]])
    assert len(readings) == np.isfinite(log[:, COLUMN_INDEX["z_v"]]).sum()


def test_tracker_takes_the_reading_of_its_sensor_kind():
    with pytest.raises(InputError, match="feed_wheels"):
        Tracker(load_scenario("encoders")).feed_twist(0.0, [0.1, 0.0])
    with pytest.raises(InputError, match='needs sensors.twist_kind = "encoders_gyro"'):
        Tracker(load_scenario("report")).feed_wheels(0.0, [1.0, 1.0, 0.0])
    with pytest.raises(InputError, match="shape"):
        Tracker(load_scenario("encoders")).feed_wheels(0.0, [1.0, 1.0])


def test_replay_refuses_the_encoder_sensor():
    sc = load_scenario("encoders", {"sim.duration": 0.5})
    series = Series(np.array([0.0]), np.zeros((1, 2)))
    truth = Series(np.array([0.0]), np.zeros((1, 3)))
    with pytest.raises(InputError, match='set sensors.twist_kind = "twist"'):
        replay(sc, series, None, truth, series)
