"""Lowering: a validated scenario → the records the compiled loop runs on.

:func:`kernel_inputs` translates the pydantic scenario (names, optional settings, defaults
derived from other settings) into the frozen records of ``neurotrack.params`` and
``neurotrack.sensors`` that :func:`neurotrack.loop.run_loop` takes, plus the run's random
numbers.  Every kind name becomes its registry code here.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.stats import chi2

from neurotrack.actuators import Actuator
from neurotrack.control.lqr import GainSchedule, gain_schedule
from neurotrack.control.tracking_error import wrap_angle
from neurotrack.estimation.noise_model import input_error_rates
from neurotrack.estimation.pose_model import ANGLE
from neurotrack.estimation.unscented import sigma_weights
from neurotrack.loop import LoopInputs
from neurotrack.params import (
    CONTROLLER,
    DISTURBANCE,
    ENCODERS_GYRO,
    ESTIMATOR,
    HOLD,
    INTEGRATOR,
    LAG_HANDLING,
    LQR,
    MODE,
    MOTION_MODEL,
    PLANT,
    PLANT_MUJOCO,
    TWIST_KIND,
    TWIST_READING,
    VEL_KF,
    VELOCITY_FILTER,
    Disturbance,
    Estimator,
    Gains,
    Robot,
    Sim,
    ideal_plant,
    wheel_filter,
)
from neurotrack.plants.mujoco import chassis_state
from neurotrack.reference import reference_from_config, reference_state
from neurotrack.sensors import (
    NoiseDraws,
    SensorParams,
    draw_noise,
    noise_generators,
    seed_noise,
)
from neurotrack.wheel_sensors import WheelSensor, wheels_off

VARIANCE_FLOOR = 1e-12
"""Smallest variance put on a diagonal the user left at 0: filters need S = P + R > 0."""


def _diag(values) -> np.ndarray:
    return np.diag(np.maximum(np.asarray(values, dtype=float) ** 2, VARIANCE_FLOOR))


def _matrix(value, default) -> np.ndarray:
    return np.array(value, dtype=float) if value is not None else default


def _sensor(
    std, rate, dropout, out_p, out_size, latency, jitter, dt, angle, enabled
) -> SensorParams:
    period = 1 if rate is None else round(1.0 / (rate * dt))
    std = [float(v) if enabled else 0.0 for v in std] + [0.0] * (3 - len(std))
    return SensorParams(
        std[0],
        std[1],
        std[2],
        period,
        float(dropout) if enabled else 0.0,
        float(out_p) if enabled else 0.0,
        float(out_size),
        int(latency),
        angle,
        int(jitter) if enabled else 0,
    )


def wheel_sensor(scenario, robot: Robot, gate_probability, kf_q) -> WheelSensor:
    """The encoders + gyro sensor's record (``wheels_off()`` for the [v, ω] reading).

    The filter's model is the nominal sensor's, also with ``noise.enabled`` false (which
    zeroes the sensor's random effects but not its quantisation); every variance is at
    least ``VARIANCE_FLOOR``.  The window error's variances come from the KF's process
    noise ``kf_q`` (see ``neurotrack.estimation.wheel_kf``).
    """
    sn = scenario.sensors
    if TWIST_KIND.code(sn.twist_kind) == TWIST_READING:
        return wheels_off()
    dt = float(scenario.sim.dt)
    period = scenario.twist_period_steps
    read_time = period * dt
    resolution = 2.0 * math.pi / int(sn.encoder_ticks)
    gyro_std = float(sn.gyro_noise_density) / math.sqrt(read_time)
    bias_step = float(sn.gyro_bias_walk) * math.sqrt(dt)
    on = bool(scenario.noise.enabled)
    p = gate_probability
    r, l = robot.wheel_radius, robot.half_track
    spread = (4.0 * period**2 - 1.0) / (12.0 * period)
    q_v, q_w = float(kf_q[0, 0]), float(kf_q[1, 1])
    return WheelSensor(
        ENCODERS_GYRO,
        resolution,
        robot.wheel_radius,
        robot.half_track,
        period,
        read_time,
        float(sn.wheel_slip_std) if on else 0.0,
        gyro_std if on else 0.0,
        bias_step if on else 0.0,
        float(sn.gyro_bias_std) if on else 0.0,
        1.0 if on else 0.0,
        max(2.0 * resolution**2 / 12.0 / read_time**2, VARIANCE_FLOOR),
        float(sn.wheel_slip_std) ** 2,
        max(gyro_std**2, VARIANCE_FLOOR),
        max(bias_step**2, VARIANCE_FLOOR),
        max(float(sn.gyro_bias_std) ** 2, VARIANCE_FLOOR),
        math.inf if p is None else float(chi2.ppf(p, 3)),
        float(sn.twist_dropout) if on else 0.0,
        float(sn.twist_outlier_probability) if on else 0.0,
        float(sn.twist_outlier_size),
        (q_v + l * l * q_w) / (r * r) * spread,
        (q_v - l * l * q_w) / (r * r) * spread,
    )


def wheel_twist_variance(wheels: WheelSensor, wheel_speed_sq: float) -> np.ndarray:
    """The per-step [v, ω] reading variance that stands for the encoders (2×2 diagonal).

    What the pose filter's input noise needs is the velocity estimate's error at low
    frequency (``input_error_rates``). There the gyro says nothing about ω, since its bias
    is estimated from the encoders, so both come from the encoders alone: with
    e = σ_q² + σ_w² + σ_s² ω̄² per wheel (ω̄² a typical squared wheel speed) and c_w between
    the wheels, v = r(ω_R + ω_L)/2 has r²(e + c_w)/2 and ω = r(ω_R - ω_L)/(2l) has
    r²(e - c_w)/(2l²).

    Parameters
    ----------
    wheels : WheelSensor
    wheel_speed_sq : float
        ω̄², (rad/s)².

    Returns
    -------
    ndarray, shape (2, 2)
        diag([(m/s)², (rad/s)²]).
    """
    r, l = wheels.radius, wheels.half_track
    e = wheels.quant_var + wheels.window_var + wheels.filter_slip_var * wheel_speed_sq
    c = wheels.window_cov
    v_var = r * r * (e + c) / 2.0
    w_var = r * r * (e - c) / (2.0 * l * l)
    return np.diag([v_var, w_var])


def mean_wheel_speed_sq(scenario, robot: Robot) -> float:
    """Mean of (ω_R² + ω_L²)/2 along the reference, (rad/s)² (sampled every SCHEDULE_SAMPLE)."""
    reference = reference_from_config(scenario.reference)
    duration = float(scenario.sim.duration)
    times = np.arange(0.0, duration + SCHEDULE_SAMPLE, SCHEDULE_SAMPLE)
    states = np.array([reference_state(reference, min(t, duration))[3:5] for t in times])
    r, l = robot.wheel_radius, robot.half_track
    right = (states[:, 0] + l * states[:, 1]) / r
    left = (states[:, 0] - l * states[:, 1]) / r
    return float(np.mean(0.5 * (right**2 + left**2)))


def jittered(twist: SensorParams, pose: SensorParams) -> bool:
    """Whether a run draws latency jitter (:func:`neurotrack.sensors.draw_noise`)."""
    return twist.jitter > 0 or pose.jitter > 0


def kf_drag_terms(es, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The KF's drag records over a step: (D Δt, [κ_v Δt, κ_ω Δt, ℓ, c_t Δt]); zeros
    when unset.

    Parameters
    ----------
    es : neurotrack.scenario.EstimatorConfig
        ``kf_drag`` (1/s), ``kf_caster_friction`` (m/s² and rad/s² per N·m),
        ``kf_caster_arm`` (m) and ``kf_turn_drag`` (s/rad²).
    dt : float
        Control step, s.
    """
    drag = np.zeros((2, 2)) if es.kf_drag is None else np.array(es.kf_drag, dtype=float) * dt
    friction = np.zeros(4)
    if es.kf_caster_friction is not None:
        friction[:2] = np.array(es.kf_caster_friction, dtype=float) * dt
        friction[2] = float(es.kf_caster_arm)
    if es.kf_turn_drag is not None:
        friction[3] = float(es.kf_turn_drag) * dt
    return drag, friction


def estimator_inputs(scenario, robot: Robot):
    """The filters' and sensors' records for a scenario.

    An initial estimate left unset is the true initial state plus an error drawn from
    the initial covariance (its own random stream, applied by
    :func:`neurotrack.loop.initial_estimate`; none when ``noise.enabled`` is false), so that
    the filter's initial covariance tells the truth about its initial error.

    Defaults: a matrix left unset is derived from the sensor and noise settings —
    KF R = diag(v_std², ω_std²), Q = diag((accel_std·dt)², (angular_accel_std·dt)²);
    pose R = diag(pose_std², pose_std², heading_std²); pose Q derived each step from the
    velocity estimate's error (:func:`input_error_rates`, ``input_noise_cov``) plus a
    floor of ``VARIANCE_FLOOR``.  They describe the nominal sensors even when
    ``noise.enabled`` is false.

    With ``sensors.twist_kind = "encoders_gyro"`` the pose filter's input noise takes the
    [v, ω] variance of :func:`wheel_twist_variance` (at the reference's mean squared wheel
    speed, :func:`mean_wheel_speed_sq`) in place of the twist sensor's R.

    Returns
    -------
    tuple
        (Estimator, twist SensorParams, pose SensorParams, accel_std array, WheelSensor).
    """
    es, sn, nz = scenario.estimator, scenario.sensors, scenario.noise
    dt = float(scenario.sim.dt)
    velocity_filter = VELOCITY_FILTER.code(es.velocity_filter)
    wm, wc, npl = sigma_weights(3, es.alpha, es.beta, es.kappa)
    kf_b = robot.input_matrix * dt
    kf_q = _matrix(es.kf_q, np.diag([(nz.accel_std * dt) ** 2, (nz.angular_accel_std * dt) ** 2]))
    kf_r = _matrix(es.kf_r, _diag([sn.v_std, sn.omega_std]))
    wheels = wheel_sensor(scenario, robot, es.gate_probability, kf_q)
    if es.pose_q is None:
        pose_q = np.eye(3) * VARIANCE_FLOOR
        if wheels.kind == TWIST_READING:
            input_r = kf_r
        else:
            input_r = wheel_twist_variance(wheels, mean_wheel_speed_sq(scenario, robot))
        pose_q_input = input_error_rates(kf_q, input_r, dt, velocity_filter == VEL_KF)
    else:
        pose_q = np.array(es.pose_q, dtype=float)
        pose_q_input = np.zeros(2)
    pose_r = _matrix(es.pose_r, _diag([sn.pose_std, sn.pose_std, sn.heading_std]))
    p = es.gate_probability
    gate_twist = math.inf if p is None else float(chi2.ppf(p, 2))
    gate_pose = math.inf if p is None else float(chi2.ppf(p, 3))
    on = bool(nz.enabled)
    initial_std = np.zeros(5)
    if es.initial_pose is not None:
        pose0 = np.array(es.initial_pose, dtype=float)
    else:
        pose0 = np.array(scenario.initial.pose, dtype=float)
        if on:
            initial_std[:3] = es.initial_pose_std
    pose0[2] = wrap_angle(float(pose0[2]))
    if es.initial_twist is not None:
        twist0 = np.array(es.initial_twist, dtype=float)
    else:
        twist0 = np.array(scenario.initial.twist, dtype=float)
        if on:
            initial_std[3:] = es.initial_twist_std
    est = Estimator(
        ESTIMATOR.code(es.kind),
        velocity_filter,
        wm,
        wc,
        float(npl),
        kf_b,
        kf_q,
        kf_r,
        pose_q,
        pose_r,
        pose_q_input,
        gate_twist,
        gate_pose,
        pose0,
        _diag(es.initial_pose_std),
        twist0,
        _diag(es.initial_twist_std),
        initial_std,
        LAG_HANDLING.code(es.lag_handling),
        round(float(es.history) / dt),
        0 if es.gate_reset is None else int(es.gate_reset),
        MOTION_MODEL.code(es.motion_model),
        *kf_drag_terms(es, dt),
        wheel_filter(wheels),
    )
    twist = _sensor(
        [sn.v_std, sn.omega_std],
        sn.twist_rate,
        sn.twist_dropout,
        sn.twist_outlier_probability,
        sn.twist_outlier_size,
        sn.twist_latency,
        sn.twist_latency_jitter,
        dt,
        -1,
        on,
    )
    pose = _sensor(
        [sn.pose_std, sn.pose_std, sn.heading_std],
        sn.pose_rate,
        sn.pose_dropout,
        sn.pose_outlier_probability,
        sn.pose_outlier_size,
        sn.pose_latency,
        sn.pose_latency_jitter,
        dt,
        ANGLE,
        on,
    )
    accel = np.array([nz.accel_std, nz.angular_accel_std], dtype=float) if on else np.zeros(2)
    return est, twist, pose, accel, wheels


_NO_SCHEDULE = GainSchedule(np.zeros(1), np.zeros(1), np.zeros((1, 1, 2, 3)), 1.0)
"""The placeholder schedule of the laws other than lqr (one record type for every law)."""

SCHEDULE_SAMPLE = 0.05
"""Spacing of the reference samples the LQR schedule's ranges are taken from, s."""


def lqr_schedule(reference, duration: float, config) -> GainSchedule:
    """The LQR gain schedule over the (v_d, ω_d) the run's reference goes through.

    The reference is sampled every ``SCHEDULE_SAMPLE`` s over [0, duration]; the ranges of
    max(v_d, v_floor) and ω_d, widened by 5 % of their width, span the grid of
    ``neurotrack.control.lqr.gain_schedule`` (an axis of zero width gets one node, so a
    circle's or a line's gain is exact). Cached: a batch or a benchmark builds it once.

    Parameters
    ----------
    reference : neurotrack.params.Reference
    duration : float
        Run length, s.
    config : neurotrack.scenario.schema.LqrConfig

    Returns
    -------
    GainSchedule
    """
    times = np.arange(0.0, duration + SCHEDULE_SAMPLE, SCHEDULE_SAMPLE)
    states = np.array([reference_state(reference, min(t, duration))[3:5] for t in times])
    v = np.maximum(states[:, 0], config.v_floor)
    bounds = []
    for values in (v, states[:, 1]):
        lo, hi = float(values.min()), float(values.max())
        pad = 0.05 * (hi - lo)
        bounds.append((lo - pad, hi + pad))
    v_lo = max(bounds[0][0], config.v_floor)
    return _cached_schedule(
        (v_lo, bounds[0][1]), bounds[1], tuple(config.q), tuple(config.r), float(config.v_floor)
    )


@functools.lru_cache(maxsize=64)
def _cached_schedule(v_range, w_range, q, r, v_floor) -> GainSchedule:
    return gain_schedule(v_range, w_range, list(q), list(r), v_floor=v_floor)


def kernel_inputs(scenario, draw: bool = True, physics=None):
    """Translate a validated scenario into the compiled loop's arguments.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
    draw : bool
        Seed the run's random streams from ``sim.seed`` (a batch seeds its own per robot
        inside the compiled loop; the slot is then ``None``).
    physics : neurotrack.plants.mujoco.PhysicsPlant, optional
        The built MuJoCo robot, needed when ``plant.kind = "mujoco"``.  The caller holds
        it for as long as the loop runs: the loop reaches its model and data by address.

    Returns
    -------
    tuple
        The arguments of :func:`neurotrack.loop.run_loop` but the log: (LoopInputs, the
        run's streams (``neurotrack.sensors.seed_noise``) or None).

    Raises
    ------
    ValueError
        A MuJoCo scenario without ``physics``.
    """
    rb, ct, ds, sm = scenario.robot, scenario.controller, scenario.disturbance, scenario.sim
    limit = np.inf if rb.torque_limit is None else float(rb.torque_limit)
    robot = Robot(
        float(rb.mass), float(rb.inertia), float(rb.wheel_radius), float(rb.half_track), limit
    )
    pp = ct.pure_pursuit
    gains = Gains(
        CONTROLLER.code(ct.kind),
        float(ct.c1),
        float(ct.c2),
        float(ct.c3),
        float(ct.c4),
        float(ct.c5),
        float(ct.a1),
        float(ct.b1),
        float(ct.d1),
        int(scenario.control_period_steps),
        HOLD.code(ct.hold),
        float(ct.v_min),
        float(ct.v_max),
        float(ct.omega_max),
        float(ct.accel_max),
        float(ct.angular_accel_max),
        float(pp.lookahead_time),
        float(pp.lookahead_min),
        float(pp.lookahead_max),
        float(pp.min_radius),
        float(pp.regulated_min_speed),
        float(pp.speed_gain),
        float(pp.filter_time),
    )
    reference = reference_from_config(scenario.reference)
    ac = scenario.actuator
    actuator = Actuator(
        float(ac.dead_band),
        float(ac.gain),
        int(scenario.actuator_delay_steps),
        float(ac.time_constant),
        limit,
        math.inf if ac.wheel_speed_limit is None else float(ac.wheel_speed_limit),
    )
    if gains.kind == LQR:
        schedule = lqr_schedule(reference, float(sm.duration), ct.lqr)
    else:
        schedule = _NO_SCHEDULE
    dist = Disturbance(
        DISTURBANCE.code(ds.kind),
        float(ds.force),
        float(ds.moment),
        float(ds.start),
        float(ds.frequency),
    )
    sim = Sim(
        float(sm.dt), int(scenario.n_steps), MODE.code(sm.mode), INTEGRATOR.code(sm.integrator)
    )
    est, twist, pose, accel, wheels = estimator_inputs(scenario, robot)
    noise = seed_noise(int(sm.seed)) if draw else None
    pose0, twist0 = scenario.initial.pose, scenario.initial.twist
    if PLANT.code(scenario.plant.kind) == PLANT_MUJOCO:
        if physics is None:
            raise ValueError(
                'plant.kind = "mujoco": pass the built robot, '
                "physics=neurotrack.plants.mujoco.build_plant(scenario)"
            )
        plant = physics.record
        x, y, th, v, w = chassis_state(
            plant.qpos, plant.qvel, plant.twist_source, robot.wheel_radius, robot.half_track
        )
        z0 = (float(x), float(y), float(wrap_angle(th)), float(v), float(w), 0.0)
    else:
        plant = ideal_plant()
        z0 = (
            float(pose0[0]),
            float(pose0[1]),
            float(wrap_angle(float(pose0[2]))),
            float(twist0[0]),
            float(twist0[1]),
            0.0,
        )
    inputs = LoopInputs(
        robot,
        gains,
        reference,
        dist,
        sim,
        est,
        twist,
        pose,
        accel,
        z0,
        plant,
        actuator,
        schedule,
        wheels,
        # A single run computes each step's reference as it goes; a batch fills this once.
        np.empty((0, 7)),
    )
    return inputs, noise


def reference_draws(scenario) -> NoiseDraws:
    """The random numbers of a run of ``scenario``, drawn by NumPy's generators, one row
    per step (:func:`neurotrack.sensors.draw_noise`): the numbers the loop draws step by
    step from its own streams, for a test or a loop outside this package to rebuild a run
    from.
    """
    # The sensors' records do not depend on the plant.
    ideal = scenario.model_copy(
        update={"plant": scenario.plant.model_copy(update={"kind": "ideal"})}
    )
    inputs, _ = kernel_inputs(ideal, draw=False)
    return draw_noise(
        noise_generators(int(scenario.sim.seed)),
        inputs.sim.n_steps + 1,
        jittered(inputs.twist_sensor, inputs.pose_sensor),
        inputs.wheels.kind == ENCODERS_GYRO,
    )
