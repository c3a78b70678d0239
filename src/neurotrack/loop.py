"""The closed loop: one compiled time loop composing the per-equation kernels.

Data flow of one control step at t_k = k·dt (report equation numbers in brackets):

    reference (35, 36) → estimate seam → tracking error (33) → kinematic law (45, 46 |
    49-51) → command rate from (34) and (51) → torque law (55, 56) → saturation →
    plant step (26, 28) with the torque held over [t_k, t_k+1) → neuron step (51).

:func:`run_loop` is this flow: the filters predict, the sensors take their readings and the
filters fuse those that arrive (``neurotrack.estimation.timing``, whose functions the
:class:`neurotrack.tracker.Tracker` calls too), the estimate seam feeds the controller
(:func:`compiled_law`, reference through saturation), :func:`_judge` and :func:`_log_row`
record the step, the plant steps and :func:`_next_state` steps the neuron.  The step
functions of the controller and the log take scalars and tuples of scalars and are inlined
into the loop by LLVM (``forceinline=True``); so are the filter steps (``predict_filters``,
``receive``), whose rare replay (``refilter``) is an ordinary call.  numba compiles each of
them once, as a function of its own that every loop links, and LLVM inlines it into each.
numba counts the references of each array handed to a function, inlined or not (also
inside a record such as the ``Estimator``), an atomic round trip each, so
:func:`run_stretch` first lends itself its inputs, state and log (``neurotrack.lend``): the
same data with no reference counted.

Every kernel says whether it is inlined (``forceinline=True`` or ``False``): numba hands the
flag down to a kernel it first compiles from inside an inlined one, so that a kernel left
unmarked would be inlined or not depending on which caller compiled it first.

Compiling the loop is most of a first run's time, so the features a run may not use (the
replay, pure pursuit, LQR, the encoders + gyro sensor, the gate reset, the EKF) are arguments of
:func:`run_stretch` that are None when the run does not use them, handed down as plain
arguments to the inlined steps that branch on them: numba prunes a branch on a None
argument before typing it, so that loop compiles none of their code
(:func:`stretch_arguments`).

The plant step is the ideal model integrated here, or a MuJoCo robot stepped from inside
the same loop (``neurotrack.plants.mujoco``).

The controller only reads the estimate seam (``x_hat …``); with the oracle estimator it is
the true state.  In the kinematic mode the plant is the unicycle (26) driven by v = v_r,
ω = ω_r at every integrator stage: the continuous closed loop of the stability argument
(61)-(65), in which V1 (52) is non-increasing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from neurotrack.actuators import Actuator, actuate, actuator_on
from neurotrack.control.backstepping import (
    kinematic_command,
    kinematic_command_rate,
    lyapunov_v1,
    shunting_rate,
    shunting_step,
)
from neurotrack.control.lqr import GainSchedule, lqr_law
from neurotrack.control.pure_pursuit import pursuit_command
from neurotrack.control.torque import lyapunov_v2, torque_law
from neurotrack.control.tracking_error import error_rates, tracking_error, wrap_angle
from neurotrack.errors import InputError
from neurotrack.estimation.linalg import cholesky3, copy_matrix
from neurotrack.estimation.timing import (
    new_buffers,
    predict_filters,
    receive,
    save_prior,
    take_reading,
)
from neurotrack.estimation.wheel_kf import implied_twist
from neurotrack.layout import (
    C_ARR,
    C_BGH,
    C_ED,
    C_EL,
    C_ETH,
    C_LATE,
    C_NEES,
    C_NEES_TW,
    C_NIS,
    C_NIS_TW,
    C_OLD,
    C_OOO,
    C_PTT,
    C_PVV,
    C_PWW,
    C_PXX,
    C_PYY,
    C_REJ,
    C_REP,
    C_SAT,
    C_T,
    C_TH,
    C_THH,
    C_THR,
    C_TL,
    C_TLC,
    C_TR,
    C_TRC,
    C_UPD,
    C_V,
    C_V1,
    C_V2,
    C_VC,
    C_VCD,
    C_VH,
    C_VR,
    C_VS,
    C_W,
    C_WC,
    C_WCD,
    C_WH,
    C_WR,
    C_X,
    C_XH,
    C_XR,
    C_Y,
    C_YH,
    C_YR,
    C_ZTH,
    C_ZV,
    C_ZW,
    C_ZX,
    C_ZY,
)
from neurotrack.lend import lend
from neurotrack.metrics import metrics_add
from neurotrack.model import dynamics_rhs, saturate_torques, unicycle_rates
from neurotrack.params import (
    BIOINSPIRED,
    DYNAMIC,
    EKF,
    ENCODERS_GYRO,
    EULER,
    EXTERNAL,
    HOLD_ZERO,
    KINEMATIC,
    LAG_REFILTER,
    LQR,
    ORACLE,
    PLANT_MUJOCO,
    PURE_PURSUIT,
    UKF,
    VEL_KF,
    Disturbance,
    Estimator,
    Gains,
    Plant,
    Reference,
    Robot,
    Sim,
    WheelSensor,
)
from neurotrack.plants.mujoco import mujoco_advance
from neurotrack.reference import reference_state
from neurotrack.rng import next_double, standard_normal
from neurotrack.sensors import (
    S_BIAS0,
    S_BIAS_WALK,
    S_INITIAL,
    S_JITTER,
    S_POSE,
    S_POSE_FAULTS,
    S_PROCESS,
    S_TWIST,
    S_TWIST_FAULTS,
    S_WHEEL,
    S_WHEEL_FAULTS,
    S_WHEEL_PHASE,
    SensorParams,
    draw_normals,
    draw_uniforms,
)
from neurotrack.wheel_sensors import (
    WHEEL_STATE,
    take_wheel_reading,
    wheels_advance,
    wheels_start,
)


class LoopInputs(NamedTuple):
    """Everything a run of :func:`run_loop` is given but its random numbers and its log.

    Built from a scenario by ``neurotrack.lowering.kernel_inputs``; the robots of a batch
    share one.

    Attributes
    ----------
    robot, gains, ref, dist, sim, est : Robot, Gains, Reference, Disturbance, Sim, Estimator
        The configuration records (``neurotrack.params``).
    twist_sensor, pose_sensor : SensorParams
    accel_std : ndarray, shape (2,)
        Process-noise standard deviations [σ_a_v (m/s²), σ_a_ω (rad/s²)].
    z0 : tuple of 6 float
        Initial (x, y, θ, v, ω, v_s).
    plant : Plant
        The plant to advance (``neurotrack.params.ideal_plant()`` for the model).
    actuator : Actuator
        The actuator chain between the torque law and the wheels
        (``neurotrack.actuators.actuator_off`` for none).
    schedule : GainSchedule
        The LQR gains (a one-node placeholder for the other laws).
    wheels : WheelSensor
        The encoders + gyro twist sensor (``neurotrack.params.wheels_off()`` when the twist
        sensor reads [v, ω]); the KF's model of it is ``est.wheel_filter``.
    references : ndarray, shape (n_steps + 1, 7) or (0, 7)
        The reference at every step (``neurotrack.reference.reference_table``), which the
        robots of a batch share and compute once; empty for a single run, which computes
        each step's reference as it goes (``reference_state``, the same numbers).
    """

    robot: Robot
    gains: Gains
    ref: Reference
    dist: Disturbance
    sim: Sim
    est: Estimator
    twist_sensor: SensorParams
    pose_sensor: SensorParams
    accel_std: np.ndarray
    z0: tuple
    plant: Plant
    actuator: Actuator
    schedule: GainSchedule
    wheels: WheelSensor
    references: np.ndarray


# Inlined, like integrate_step and dynamics_rhs: numba passes a record to a function it calls
# field by field, so each call copied the robot, gains, reference and disturbance records
# onto the stack (some 60 words), five calls a step with RK4; inlined, the loop reads only
# the fields it uses (the report loop 17-20 % faster, bit for bit the same results).
@njit(cache=True, forceinline=True)
def closed_loop_rhs(t, z, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode):
    """Right-hand side of the plant being integrated.

    Dynamic mode: the robot dynamics (26), (28) with the torques held.  Kinematic mode:
    the unicycle (26) with v = v_r, ω = ω_r from the law evaluated at (t, z) (45-46 or
    49-50) and the neuron (51) integrated alongside.

    Parameters
    ----------
    t : float
        Time, s.
    z : tuple of 6 float
        (x, y, θ, v, ω, v_s), see ``neurotrack.model``.
    tau_r, tau_l : float
        Held wheel torques, N·m (dynamic mode).
    a_v, a_w : float
        Held process-noise accelerations, m/s², rad/s² (dynamic mode).
    robot, gains, ref, dist, mode
        The loop's configuration records.

    Returns
    -------
    tuple of 6 float
        ż.
    """
    if mode == KINEMATIC:
        x_d, y_d, th_d, v_d, w_d, _, _ = reference_state(ref, t)
        e_d, e_l, e_th = tracking_error(z[0], z[1], z[2], x_d, y_d, th_d)
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, z[5], v_d, w_d)
        vs_dot = 0.0
        if gains.kind == BIOINSPIRED:
            vs_dot = shunting_rate(z[5], e_d, gains.a1, gains.b1, gains.d1)
        xd, yd, thd = unicycle_rates(z[2], v_r, w_r)
        return xd, yd, thd, 0.0, 0.0, vs_dot
    return dynamics_rhs(t, z, tau_r, tau_l, robot, dist, a_v, a_w)


@njit(cache=True, forceinline=True)
def _axpy(z, h, k):
    return (
        z[0] + h * k[0],
        z[1] + h * k[1],
        z[2] + h * k[2],
        z[3] + h * k[3],
        z[4] + h * k[4],
        z[5] + h * k[5],
    )


@njit(cache=True, forceinline=True)
def integrate_step(method, t, z, dt, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode):
    """One step of the plant ODE: classical RK4 or forward Euler.

    RK4: z₊ = z + dt/6 (k1 + 2k2 + 2k3 + k4) with the stages at t, t + dt/2, t + dt/2,
    t + dt (global error O(dt⁴)); Euler: z₊ = z + dt·f(t, z) (O(dt)).

    Parameters
    ----------
    method : int
        ``RK4`` or ``EULER``.
    t, dt : float
        Step start and length, s.
    z : tuple of 6 float
        State at t.
    tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode
        As for :func:`closed_loop_rhs`.

    Returns
    -------
    tuple of 6 float
        State at t + dt.
    """
    k1 = closed_loop_rhs(t, z, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode)
    if method == EULER:
        return _axpy(z, dt, k1)
    h = 0.5 * dt
    z2 = _axpy(z, h, k1)
    k2 = closed_loop_rhs(t + h, z2, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode)
    z3 = _axpy(z, h, k2)
    k3 = closed_loop_rhs(t + h, z3, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode)
    z4 = _axpy(z, dt, k3)
    k4 = closed_loop_rhs(t + dt, z4, tau_r, tau_l, a_v, a_w, robot, gains, ref, dist, mode)
    s = dt / 6.0
    return (
        z[0] + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        z[1] + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        z[2] + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        z[3] + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        z[4] + s * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        z[5] + s * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
    )


@njit(cache=True, forceinline=False)
def initial_estimate(est, normal):
    """The filters' initial estimates: the configured ones plus their random error.

    Parameters
    ----------
    est : Estimator
    normal : ndarray, shape (5,)
        Standard normal draws of the run's initial-estimate stream.

    Returns
    -------
    tuple of ndarray
        (pose, shape (3,), θ wrapped; twist, shape (2,)).
    """
    pose = est.pose0.copy()
    twist = est.twist0.copy()
    std = est.initial_std
    for i in range(3):
        pose[i] += std[i] * normal[i]
    pose[2] = wrap_angle(pose[2])
    for i in range(2):
        twist[i] += std[3 + i] * normal[3 + i]
    return pose, twist


@njit(cache=True, forceinline=True)
def pose_nees(x, y, theta, mean, cov):
    """Normalised estimation error squared eᵀ P⁻¹ e of a pose estimate (θ error wrapped).

    Solved through the 3×3 Cholesky factor on scalars (L y = e, NEES = |y|²): this runs
    at every step.  NaN if P is not positive definite.
    """
    e0 = x - mean[0]
    e1 = y - mean[1]
    e2 = wrap_angle(theta - mean[2])
    ok, l00, l10, l20, l11, l21, l22 = cholesky3(
        cov[0, 0], cov[1, 0], cov[2, 0], cov[1, 1], cov[2, 1], cov[2, 2]
    )
    if not ok:
        return math.nan
    y0 = e0 / l00
    y1 = (e1 - l10 * y0) / l11
    y2 = (e2 - l20 * y0 - l21 * y1) / l22
    return y0 * y0 + y1 * y1 + y2 * y2


@njit(cache=True, forceinline=True)
def twist_nees(v, w, mean, cov):
    """NEES eᵀ P⁻¹ e of the twist estimate [v̂, ω̂] from its 2×2 covariance (written out:
    this runs at every step).  NaN if P is not positive definite."""
    e0 = v - mean[0]
    e1 = w - mean[1]
    p00, p01, p11 = cov[0, 0], 0.5 * (cov[0, 1] + cov[1, 0]), cov[1, 1]
    det = p00 * p11 - p01 * p01
    if not (det > 0.0 and p00 > 0.0):
        return math.nan
    return (p11 * e0 * e0 - 2.0 * p01 * e0 * e1 + p00 * e1 * e1) / det


@njit(cache=True, forceinline=True)
def _law(reference, seam, error, v_s, gains, mode, v_axis, w_axis, gain, v_floor, lqr):
    """A compiled kinematic law at an update: command → command rate.

    Parameters
    ----------
    reference : tuple of 7 float
        (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d) at t, see ``reference_state``.
    seam : tuple of 5 float
        The estimate (x̂, ŷ, θ̂, v̂, ω̂) the controller reads.
    error : tuple of 3 float
        The controller's tracking error (e_D, e_L, e_θ) (33) of ``seam`` against ``reference``.
    v_s : float
        Neuron state, m/s.
    gains : Gains
    mode : int
        ``sim.mode``.
    v_axis, w_axis, gain, v_floor : ndarray, ndarray, ndarray, float
        The LQR gain schedule (``neurotrack.control.lqr.GainSchedule``); unused by the others.
    lqr : bool or None
        None when ``gains.kind`` is not LQR: the LQR law is then not compiled (numba prunes
        a branch on a None argument before typing it, :func:`run_stretch`).

    Returns
    -------
    tuple
        (the command (v_r, ω_r, v̇_r, ω̇_r); the seam as used, whose (v̂, ω̂) are (v_r, ω_r)
        in the kinematic mode).
    """
    x_h, y_h, th_h, v_h, w_h = seam
    _, _, _, v_d, w_d, vd_dot, wd_dot = reference
    e_d, e_l, e_th = error
    if lqr is not None and gains.kind == LQR:
        de_d, de_l, de_th = error_rates(e_d, e_l, e_th, v_h, w_h, v_d, w_d)
        v_r, w_r, vr_dot, wr_dot = lqr_law(
            v_axis,
            w_axis,
            gain,
            v_floor,
            e_d,
            e_l,
            e_th,
            de_d,
            de_l,
            de_th,
            v_d,
            w_d,
            vd_dot,
            wd_dot,
        )
    else:
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, v_s, v_d, w_d)
        if mode == KINEMATIC:
            v_h, w_h = v_r, w_r
        de_d, de_l, de_th = error_rates(e_d, e_l, e_th, v_h, w_h, v_d, w_d)
        vr_dot, wr_dot, _ = kinematic_command_rate(
            gains, e_d, e_l, e_th, de_d, de_l, de_th, v_s, v_d, vd_dot, wd_dot
        )
    return (v_r, w_r, vr_dot, wr_dot), (x_h, y_h, th_h, v_h, w_h)


@njit(cache=True, forceinline=True)
def _held(hold, t, kind):
    """The command between updates: the last one moved on at its rates (ramp), or held.

    ``hold`` = (v_r, ω_r, v̇_r, ω̇_r, t_k) of the last update; ``kind`` = ``gains.hold``.
    """
    v_r, w_r, vr_dot, wr_dot, t_k = hold
    if kind == HOLD_ZERO:
        return v_r, w_r, 0.0, 0.0
    h = t - t_k
    return v_r + vr_dot * h, w_r + wr_dot * h, vr_dot, wr_dot


@njit(cache=True, forceinline=True)
def _judge(filtering, z, reference, error, command, gains):
    """What the log and the metrics judge: the true tracking error, not the controller's.

    Returns
    -------
    tuple of 5 float
        (true e_D, e_L, e_θ (the controller's with the oracle); V1 (52); V2 (59)).
    """
    if filtering:
        te_d, te_l, te_th = tracking_error(
            z[0], z[1], z[2], reference[0], reference[1], reference[2]
        )
    else:
        te_d, te_l, te_th = error
    v1 = lyapunov_v1(gains, te_d, te_l, te_th, z[5])
    return te_d, te_l, te_th, v1, lyapunov_v2(v1, command[0], command[1], z[3], z[4])


@njit(cache=True, forceinline=True)
def compiled_law(
    ref, t, k, period_s, reference, seam, error, v_s, gains, mode, schedule, pp, pursuit, lqr
):
    """The compiled controller at an update step: regulated pure pursuit, or a law of
    :func:`_law`; the one dispatch the loop and :class:`neurotrack.tracker.Tracker` use.

    Parameters
    ----------
    ref : Reference
    t : float
        t_k, s.
    k : int
        The step (pure pursuit starts its filter at k = 0).
    period_s : float
        The control period, s.
    reference, seam, error, v_s, gains, mode
        As for :func:`_law`.
    schedule : tuple
        (v_axis, w_axis, gain, v_floor) of the LQR gain schedule.
    pp : tuple of 3 float
        Pure pursuit's state (projection time, filtered v, filtered ω).
    pursuit, lqr : bool or None
        None for a law the caller never runs (pure pursuit; LQR, see :func:`_law`): numba
        then compiles no code of it.

    Returns
    -------
    tuple
        (command (v_r, ω_r, v̇_r, ω̇_r), the seam as used, pure pursuit's state after).
    """
    pp_tau, pp_vf, pp_wf = pp
    if pursuit is not None and gains.kind == PURE_PURSUIT:
        v_r, w_r, vr_dot, wr_dot, pp_tau, pp_vf, pp_wf = pursuit_command(
            ref,
            t,
            period_s,
            seam[0],
            seam[1],
            seam[2],
            seam[3],
            seam[4],
            pp_tau,
            pp_vf,
            pp_wf,
            k == 0,
            gains.pp_lookahead_time,
            gains.pp_lookahead_min,
            gains.pp_lookahead_max,
            gains.pp_min_radius,
            gains.pp_regulated_min_speed,
            gains.pp_speed_gain,
            gains.pp_filter_time,
            gains.v_min,
            gains.v_max,
            gains.omega_max,
        )
        return (v_r, w_r, vr_dot, wr_dot), seam, pp_tau, pp_vf, pp_wf
    v_axis, w_axis, gain, v_floor = schedule
    cmd, seam = _law(reference, seam, error, v_s, gains, mode, v_axis, w_axis, gain, v_floor, lqr)
    return cmd, seam, pp_tau, pp_vf, pp_wf


@njit(cache=True, forceinline=True)
def _log_row(
    log, k, t, z, reference, judged, command, seam, readings, variances, health, drive, timing
):
    """Write row k of the log by the ``neurotrack.layout`` column indices.

    Parameters
    ----------
    log : ndarray, shape (R, N_COLUMNS)
    k : int
        The row (the step's, or the scratch row of a log that keeps fewer rows).
    t : float
        t_k, s.
    z : tuple of 6 float
        The true state (x, y, θ, v, ω, v_s).
    reference : tuple of 7 float
        The reference at t (its first five are logged).
    judged : tuple of 5 float
        From :func:`_judge`.
    command : tuple of 6 float
        (v_r, ω_r, v̇_r, ω̇_r, τ_R, τ_L).
    seam : tuple of 5 float
        The estimate the controller used.
    readings : tuple of 5 float
        The readings that arrived (x, y, θ, v, ω), NaN for none.
    variances : tuple of 5 float
        Diagonals of the pose and twist covariances (0 where no filter runs).
    health : tuple
        (pose NEES, pose NIS, readings rejected, covariance repairs).
    drive : tuple of 4 float
        (τ_R, τ_L of the torque law before the limit and actuator, saturated 0/1, update 0/1).
    timing : tuple
        (twist NEES, twist NIS, readings arrived, late, out of order, too old).
    """
    log[k, C_T] = t
    log[k, C_X] = z[0]
    log[k, C_Y] = z[1]
    log[k, C_TH] = z[2]
    log[k, C_V] = z[3]
    log[k, C_W] = z[4]
    log[k, C_XR] = reference[0]
    log[k, C_YR] = reference[1]
    log[k, C_THR] = reference[2]
    log[k, C_VR] = reference[3]
    log[k, C_WR] = reference[4]
    log[k, C_ED] = judged[0]
    log[k, C_EL] = judged[1]
    log[k, C_ETH] = judged[2]
    log[k, C_VC] = command[0]
    log[k, C_WC] = command[1]
    log[k, C_VCD] = command[2]
    log[k, C_WCD] = command[3]
    log[k, C_TR] = command[4]
    log[k, C_TL] = command[5]
    log[k, C_VS] = z[5]
    log[k, C_V1] = judged[3]
    log[k, C_V2] = judged[4]
    log[k, C_XH] = seam[0]
    log[k, C_YH] = seam[1]
    log[k, C_THH] = seam[2]
    log[k, C_VH] = seam[3]
    log[k, C_WH] = seam[4]
    log[k, C_ZX] = readings[0]
    log[k, C_ZY] = readings[1]
    log[k, C_ZTH] = readings[2]
    log[k, C_ZV] = readings[3]
    log[k, C_ZW] = readings[4]
    log[k, C_PXX] = variances[0]
    log[k, C_PYY] = variances[1]
    log[k, C_PTT] = variances[2]
    log[k, C_PVV] = variances[3]
    log[k, C_PWW] = variances[4]
    log[k, C_NEES] = health[0]
    log[k, C_NIS] = health[1]
    log[k, C_REJ] = health[2]
    log[k, C_REP] = health[3]
    log[k, C_TRC] = drive[0]
    log[k, C_TLC] = drive[1]
    log[k, C_SAT] = drive[2]
    log[k, C_UPD] = drive[3]
    log[k, C_NEES_TW] = timing[0]
    log[k, C_NIS_TW] = timing[1]
    log[k, C_ARR] = timing[2]
    log[k, C_LATE] = timing[3]
    log[k, C_OOO] = timing[4]
    log[k, C_OLD] = timing[5]


@njit(cache=True, forceinline=True)
def _next_state(moved, v_s, e_d, dt, gains, mode):
    """The state at k + 1 from the plant's: neuron step (51), heading wrapped.

    In the dynamic mode the neuron is stepped with the controller's e_D held (0 for the
    conventional law); in the kinematic mode the integrator carried it.

    Parameters
    ----------
    moved : tuple of 6 float
        The plant's state at k + 1 (its v_s is the one at k in the dynamic mode).
    v_s : float
        Neuron state at k, m/s.
    e_d : float
        The controller's driving error at k, m.
    dt : float
        Step, s.
    gains : Gains
    mode : int
        ``sim.mode``.
    """
    if mode == DYNAMIC:
        if gains.kind == BIOINSPIRED:
            v_s = shunting_step(v_s, e_d, dt, gains.a1, gains.b1, gains.d1)
        else:
            v_s = 0.0
    else:
        v_s = moved[5]
    return (moved[0], moved[1], wrap_angle(moved[2]), moved[3], moved[4], v_s)


@njit(cache=True, forceinline=True)
def _finite(z):
    return (
        math.isfinite(z[0])
        and math.isfinite(z[1])
        and math.isfinite(z[2])
        and math.isfinite(z[3])
        and math.isfinite(z[4])
        and math.isfinite(z[5])
    )


class LoopState(NamedTuple):
    """Everything the loop carries from one step to the next, so that it can stop and resume.

    A run of a compiled law goes through in one call; a Python controller's run stops at
    each of its update steps (after the filters took the step's readings) and resumes with
    the command the controller gave (:func:`run_stretch`). The arrays are allocated once per
    run by :func:`initial_state` and updated in place.

    Attributes
    ----------
    z : ndarray, shape (6,)
        True state (x, y, θ, v, ω, v_s) at the current step.
    pose_hat, pose_cov : ndarray, shapes (3,), (3, 3)
        Pose filter mean and covariance.
    twist_hat, twist_cov : ndarray, shapes (2,), (2, 2)
        Twist filter mean and covariance.
    q_pose : ndarray, shape (3, 3)
        Pose process noise of the current step.
    tau : ndarray, shape (2,)
        The torque the KF takes as its input: the torque law's output within the torque
        limit, N·m (what the robot's computer knows; the actuator is not modelled).
    truth : ndarray, shape (1, 5)
        The true (x, y, θ, v, ω) of the current step, as the sensors read it.
    z_twist, z_pose : ndarray, shapes (2,), (3,)
        The last readings that arrived at the current step.
    law : ndarray, shape (4,)
        Controller state: [e_D of the last update (the neuron's input, m), pure pursuit's
        τ_p (s), v_f (m/s), ω_f (rad/s)].
    hold : ndarray, shape (5,)
        The last update (v_r, ω_r, v̇_r, ω̇_r, t_k).
    act_delay, act_lag : ndarray, shapes (d + 1, 2), (2,)
        Actuator delay buffer and lag state (``neurotrack.actuators.actuate``).
    pause : ndarray, shape (22,)
        Where a stretch stopped: [rejected, repairs, NIS, twist read (0/1), pose read (0/1),
        the estimate (x̂, ŷ, θ̂, v̂, ω̂), the reference (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d),
        twist NIS, readings arrived, late, out of order, too old].
    command : ndarray, shape (4,)
        The Python controller's command (v_r, ω_r, v̇_r, ω̇_r) to resume with.
    twist_buffer, pose_buffer : ndarray, shape (B, BUFFER_WIDTH)
        The readings on their way and those a replay may fuse again
        (``neurotrack.estimation.timing``).
    prior : ndarray, shape (B, history_width) or (0, history_width)
        The filters' priors by step, for ``refilter`` (empty with ``ignore``).
    tau_history : ndarray, shape (B, 2) or (0, 2)
        The KF's input torques by step, for ``refilter``.
    timing : ndarray, shape (4,)
        Latest stamp arrived and consecutive rejections, per sensor.
    stamps : ndarray of int64, shape (2, S)
        Scratch for the stamps arriving at a step.
    wheel : ndarray, shape (WHEEL_STATE,)
        The encoders + gyro sensor's truth: wheel angles, encoder counts, gyro bias
        (``neurotrack.wheel_sensors.wheels_start``); with that sensor ``twist_hat`` and
        ``twist_cov`` are [v̂, ω̂, b̂_g] (3,) and its (3, 3) covariance.
    metrics : ndarray, shape (N_ACCUMULATOR,) or (0,)
        The run's metrics accumulator (``neurotrack.metrics.metrics_add`` on every row the
        loop writes), or none.
    keep : int
        Which rows the log keeps: row k goes to log row k // keep when k % keep == 0, every
        other row to the log's last row, a scratch row (1: every row, the full record;
        0: none, a log of one scratch row).
    noise : ndarray of uint64, shape (len(STREAMS), 4)
        The run's random streams (``neurotrack.sensors.seed_noise``), drawn as the run goes.
    scratch : tuple of ndarray
        Work space of a step: the filters' (pose (3,), covariance (3, 3), sigma points
        (7, 3) twice, (5, 3, 3)), then the step's draws (process (1, 2), twist (1, 2), pose
        (1, 3), twist faults (1, 4), pose faults (1, 5), jitter (1, 2), wheels (1, 3), wheel
        faults (1, 5), bias walk (1, 1)).  Held here, not allocated by :func:`run_stretch`,
        so that the loop can lend it (``neurotrack.lend``).
    """

    z: np.ndarray
    pose_hat: np.ndarray
    pose_cov: np.ndarray
    twist_hat: np.ndarray
    twist_cov: np.ndarray
    q_pose: np.ndarray
    tau: np.ndarray
    truth: np.ndarray
    z_twist: np.ndarray
    z_pose: np.ndarray
    law: np.ndarray
    hold: np.ndarray
    act_delay: np.ndarray
    act_lag: np.ndarray
    pause: np.ndarray
    command: np.ndarray
    twist_buffer: np.ndarray
    pose_buffer: np.ndarray
    prior: np.ndarray
    tau_history: np.ndarray
    timing: np.ndarray
    stamps: np.ndarray
    wheel: np.ndarray
    metrics: np.ndarray
    keep: int
    noise: np.ndarray
    scratch: tuple


@njit(cache=True, forceinline=False)
def initial_state(inputs, noise, keep, metrics):
    """The loop's state at t = 0 (see :class:`LoopState`).

    Parameters
    ----------
    inputs : LoopInputs
    noise : ndarray of uint64, shape (len(STREAMS), 4)
        The run's streams as seeded (``neurotrack.sensors.seed_noise``); not changed: the
        state draws from its own copy, starting with the initial estimate's error.
    keep : int
        The rows the log keeps (:class:`LoopState`; 1 for the full record).
    metrics : ndarray, shape (N_ACCUMULATOR,) or (0,)
        A metrics accumulator started by ``neurotrack.metrics.metrics_start``, or none.

    Returns
    -------
    LoopState
    """
    est = inputs.est
    noise = noise.copy()
    initial = np.empty(5)
    for i in range(5):
        initial[i] = standard_normal(noise, S_INITIAL)
    bias0 = standard_normal(noise, S_BIAS0)
    phase = np.empty(2)
    for i in range(2):
        phase[i] = next_double(noise, S_WHEEL_PHASE)
    pose_hat, twist_hat = initial_estimate(est, initial)
    twist_cov = est.twist_cov0.copy()
    z = np.empty(6)
    for i in range(6):
        z[i] = inputs.z0[i]
    wheels = inputs.wheels
    wheel = np.zeros(WHEEL_STATE)
    if wheels.kind == ENCODERS_GYRO:
        # [v̂, ω̂, b̂_g]: the bias estimate starts at 0 with the initial bias's variance.
        twist_hat = np.array([twist_hat[0], twist_hat[1], 0.0])
        twist_cov = np.zeros((3, 3))
        copy_matrix(twist_cov[:2, :2], est.twist_cov0)
        twist_cov[2, 2] = wheels.filter_bias0_var
        wheels_start(wheel, z[3], z[4], bias0, phase, wheels)
    ts, ps = inputs.twist_sensor, inputs.pose_sensor
    delay = max(ts.latency + ts.jitter, ps.latency + ps.jitter)
    twist_buf, pose_buf, prior, taus, timing = new_buffers(
        delay, est.history, est.lag_handling, twist_hat.shape[0]
    )
    return LoopState(
        z,
        pose_hat,
        est.pose_cov0.copy(),
        twist_hat,
        twist_cov,
        est.pose_q.copy(),
        np.zeros(2),
        np.empty((1, 5)),
        np.full(2, np.nan),
        np.full(3, np.nan),
        np.zeros(4),
        np.zeros(5),
        np.zeros((inputs.actuator.delay_steps + 1, 2)),
        np.zeros(2),
        np.zeros(22),
        np.zeros(4),
        twist_buf,
        pose_buf,
        prior,
        taus,
        timing,
        np.zeros((2, max(delay // ts.period, delay // ps.period) + 1), dtype=np.int64),
        wheel,
        metrics,
        keep,
        noise,
        (
            np.empty(3),
            np.empty((3, 3)),
            np.empty((7, 3)),
            np.empty((7, 3)),
            np.empty((5, 3, 3)),
            np.empty((1, 2)),
            np.empty((1, 2)),
            np.empty((1, 3)),
            np.zeros((1, 4)),  # the fault draws: zeros when not drawn (run_stretch)
            np.zeros((1, 5)),
            np.empty((1, 2)),
            np.empty((1, 3)),
            np.zeros((1, 5)),
            np.empty((1, 1)),
        ),
    )


# nogil: runs on the MuJoCo plant, one model each, run side by side in threads.
@njit(cache=True, nogil=True, forceinline=False)
def run_stretch(inputs, log, state, k0, resume, priors, pursuit, lqr, encoders, resets, ekf):
    """The closed-loop time loop from step ``k0``; fills ``log`` row by row.

    Per step k: predict the filters from k-1 (KF with the torque the computer commanded,
    pose filter with the KF's posterior [v̂, ω̂] at k-1), update them with the readings
    that arrive at k, run the controller on the estimates at its update steps (k % P == 0)
    or hold its command, run the torque law (55, 56), the torque limit and the actuator,
    log, and advance the plant with the applied torque and the step's process noise held.
    The plant is the ideal model (integrated by :func:`integrate_step`) or a MuJoCo robot
    (:func:`neurotrack.plants.mujoco.mujoco_advance`); everything else is the same code.

    A Python controller's run (``gains.kind >= EXTERNAL``) stops at each update step
    after the filters' update, with the estimate and reference in ``state.pause``; the
    caller puts the command in ``state.command`` and calls again with the same k and
    ``resume=True``, which goes on from there.

    Parameters
    ----------
    inputs : LoopInputs
        The run's configuration, initial state and plant.
    log : ndarray, shape (R, N_COLUMNS)
        Output, columns as ``neurotrack.layout.COLUMNS``: the rows ``state.keep`` says (with
        keep = 1, R = n_steps + 1 and row k is t_k = k·dt).
    state : LoopState
        From :func:`initial_state` or the previous stretch; updated in place.
    k0 : int
        First step of this stretch.
    resume : bool
        Step ``k0``'s filters have run (the stretch stopped there): start with its command.
    priors : tuple of ndarray or None
        ``(state.prior, state.tau_history)`` with ``estimator.lag_handling = "refilter"``,
        else None: numba compiles the replay only into the loop that is given one, so a run
        that never refilters does not wait for it.
    pursuit, lqr, encoders, resets, ekf : bool or None
        True for each of pure pursuit, the LQR law, the encoders + gyro sensor, the gate
        reset (``estimator.gate_reset`` > 0) and the EKF that the run uses, else None: like
        the replay, each is compiled only into the loops that use it.
        :func:`stretch_arguments` gives ``priors`` and these five for a run.

    Returns
    -------
    tuple (bool, int)
        (stopped for a Python controller's command, step it stopped at) or (False, rows
        written: ``n_steps + 1``, or fewer if the state became non-finite).
    """
    # Borrowed views of everything the caller holds: the filter steps are handed some 60
    # arrays a step, each a reference-count round trip otherwise (``neurotrack.lend``).
    inputs, log, state = lend(inputs), lend(log), lend(state)
    robot, gains, ref, dist, sim, est = (
        inputs.robot,
        inputs.gains,
        inputs.ref,
        inputs.dist,
        inputs.sim,
        inputs.est,
    )
    twist_sensor, pose_sensor, accel_std = inputs.twist_sensor, inputs.pose_sensor, inputs.accel_std
    plant, actuator, schedule = inputs.plant, inputs.actuator, inputs.schedule
    references = inputs.references
    dt = sim.dt
    n = sim.n_steps
    period = gains.period
    external = gains.kind >= EXTERNAL
    filtering = sim.mode == DYNAMIC and est.kind != ORACLE
    use_kf = est.velocity_filter == VEL_KF
    ukf = est.kind == UKF
    physics = plant.kind == PLANT_MUJOCO
    actuated = actuator_on(actuator)
    # Arrays are taken out of the records once, not read from them at every step.
    pose_q_input = est.pose_q_input
    wheels, wheel = inputs.wheels, state.wheel
    wheels_on = wheels.kind == ENCODERS_GYRO
    if (
        (gains.kind == PURE_PURSUIT and pursuit is None)
        or (gains.kind == LQR and lqr is None)
        or (wheels_on and encoders is None)
        or (est.gate_reset > 0 and resets is None)
        or (est.kind == EKF and ekf is None)
    ):
        raise ValueError("run_stretch: a feature of the run is turned off (stretch_arguments)")
    tabled = references.shape[0] > 0
    if tabled and references.shape[0] != n + 1:
        raise ValueError("run_stretch: the reference table is not of this run (reference_table)")
    # The step's random numbers, drawn from the run's streams at each step (row 0): every
    # stream gives one row a step, read or not, so that row k is the k-th row of
    # ``neurotrack.sensors.draw_noise`` and a seed means the same noise as NumPy's.
    noise = state.noise
    jittered = twist_sensor.jitter > 0 or pose_sensor.jitter > 0
    # A sensor that loses no reading and makes no outlier compares its fault draws with
    # probabilities of 0 only, which no draw passes: they are not drawn (their scratch holds
    # zeros), and since every stream is its own, no other draw moves.
    twist_faulty = twist_sensor.dropout > 0.0 or twist_sensor.outlier_probability > 0.0
    pose_faulty = pose_sensor.dropout > 0.0 or pose_sensor.outlier_probability > 0.0
    wheels_faulty = wheels.dropout > 0.0 or wheels.outlier_probability > 0.0
    pose_new, pose_cov_new, sig, sig_f, work3 = state.scratch[:5]
    draw_process, draw_twist, draw_pose, draw_twist_f, draw_pose_f = state.scratch[5:10]
    jitters, draw_wheel, draw_walk = state.scratch[10], state.scratch[11:13], state.scratch[13]
    jit_twist, jit_pose = jitters[:, 0], jitters[:, 1]
    p_qpos, p_qvel, p_ctrl, p_xfrc = plant.qpos, plant.qvel, plant.ctrl, plant.xfrc
    v_axis, w_axis, gain, v_floor = (
        schedule.v_axis,
        schedule.w_axis,
        schedule.gain,
        schedule.v_floor,
    )
    pose_hat, pose_cov, twist_hat, twist_cov = (
        state.pose_hat,
        state.pose_cov,
        state.twist_hat,
        state.twist_cov,
    )
    q_pose, tau, truth, z_twist, z_pose = (
        state.q_pose,
        state.tau,
        state.truth,
        state.z_twist,
        state.z_pose,
    )
    twist_buf, pose_buf, prior, tau_hist, timing, stamps = (
        state.twist_buffer,
        state.pose_buffer,
        state.prior,
        state.tau_history,
        state.timing,
        state.stamps,
    )
    refilter = est.lag_handling == LAG_REFILTER
    if refilter and priors is None:
        raise ValueError("run_stretch: refilter needs the filters' priors (stretch_arguments)")
    law, hold, act_delay, act_lag = state.law, state.hold, state.act_delay, state.act_lag
    pause, command_in = state.pause, state.command
    acc, keep = state.metrics, state.keep
    online = acc.shape[0] > 0
    scratch = log.shape[0] - 1
    adaptive_q = pose_q_input[0] > 0.0 or pose_q_input[1] > 0.0
    work = (pose_new, pose_cov_new, sig, sig_f, work3)
    sz = state.z
    z = (sz[0], sz[1], sz[2], sz[3], sz[4], sz[5])
    e_held, pp_tau, pp_vf, pp_wf = law[0], law[1], law[2], law[3]
    held = (hold[0], hold[1], hold[2], hold[3], hold[4])
    for k in range(k0, n + 1):
        t = k * dt
        update = k % period == 0
        if resume and k == k0:
            rejected = int(pause[0])
            repairs = int(pause[1])
            nis = pause[2]
            got_twist = pause[3] > 0.0
            got_pose = pause[4] > 0.0
            seam = (pause[5], pause[6], pause[7], pause[8], pause[9])
            nis_twist = pause[17]
            arrived, late = int(pause[18]), int(pause[19])
            disorder, old = int(pause[20]), int(pause[21])
            reference = (
                pause[10],
                pause[11],
                pause[12],
                pause[13],
                pause[14],
                pause[15],
                pause[16],
            )
        else:
            for i in range(5):
                truth[0, i] = z[i]
            draw_normals(noise, S_TWIST, draw_twist)
            draw_normals(noise, S_POSE, draw_pose)
            if twist_faulty:
                draw_uniforms(noise, S_TWIST_FAULTS, draw_twist_f)
            if pose_faulty:
                draw_uniforms(noise, S_POSE_FAULTS, draw_pose_f)
            if jittered:
                draw_uniforms(noise, S_JITTER, jitters)
            if filtering and k > 0:
                repairs = predict_filters(
                    est,
                    dt,
                    use_kf,
                    ukf,
                    adaptive_q,
                    pose_hat,
                    pose_cov,
                    twist_hat,
                    twist_cov,
                    q_pose,
                    tau,
                    work,
                    encoders,
                    ekf,
                )
            else:
                repairs = 0
            if refilter:
                save_prior(prior, k % prior.shape[0], pose_hat, pose_cov, twist_hat, twist_cov)
            # The readings taken at k wait in their buffers; those that arrive at k are fused.
            if encoders is not None and wheels_on:
                # The true wheel angles and gyro bias move on to k; the encoders and the
                # gyro are read at the twist sensor's steps.
                if k > 0:
                    draw_normals(noise, S_BIAS_WALK, draw_walk)
                    wheels_advance(wheel, z[3], z[4], dt, draw_walk[0, 0], wheels)
                draw_normals(noise, S_WHEEL, draw_wheel[0])
                if wheels_faulty:
                    draw_uniforms(noise, S_WHEEL_FAULTS, draw_wheel[1])
                take_wheel_reading(
                    twist_buf, k, twist_sensor, wheels, wheel, z[4], draw_wheel, est.kf_b, tau, dt,
                    jit_twist, 0,
                )  # fmt: skip
            else:
                take_reading(
                    twist_buf, k, twist_sensor, truth, 3, draw_twist, draw_twist_f, jit_twist, 0
                )
            take_reading(pose_buf, k, pose_sensor, truth, 0, draw_pose, draw_pose_f, jit_pose, 0)
            (
                got_twist,
                got_pose,
                nis_twist,
                nis,
                rejected,
                more_repairs,
                arrived,
                late,
                disorder,
                old,
            ) = receive(
                k,
                est.lag_handling,
                est.history,
                est.gate_reset,
                filtering,
                est,
                dt,
                (use_kf, ukf, adaptive_q),
                (twist_sensor, pose_sensor),
                (twist_buf, pose_buf),
                priors,
                (pose_hat, pose_cov, twist_hat, twist_cov),
                q_pose,
                timing,
                stamps,
                (z_twist, z_pose),
                work,
                encoders,
                resets,
                ekf,
            )
            repairs += more_repairs
            if encoders is not None and wheels_on and got_twist:
                # Logged as the [v, ω] the encoders imply (the gyro reading is not logged).
                z_twist[0], z_twist[1] = implied_twist(z_twist, wheels.radius, wheels.half_track)
            # Estimator seam: the controller reads only these five numbers.
            if filtering:
                seam = (pose_hat[0], pose_hat[1], pose_hat[2], twist_hat[0], twist_hat[1])
            else:
                seam = (z[0], z[1], z[2], z[3], z[4])
            if tabled:
                reference = (
                    references[k, 0],
                    references[k, 1],
                    references[k, 2],
                    references[k, 3],
                    references[k, 4],
                    references[k, 5],
                    references[k, 6],
                )
            else:
                reference = reference_state(ref, t)
            if external and update:
                # Stop here: the caller asks the Python controller and resumes at k.
                pause[0] = rejected
                pause[1] = repairs
                pause[2] = nis
                pause[3] = 1.0 if got_twist else 0.0
                pause[4] = 1.0 if got_pose else 0.0
                for i in range(5):
                    pause[5 + i] = seam[i]
                for i in range(7):
                    pause[10 + i] = reference[i]
                pause[17] = nis_twist
                pause[18] = arrived
                pause[19] = late
                pause[20] = disorder
                pause[21] = old
                _store(sz, z, law, (e_held, pp_tau, pp_vf, pp_wf), hold, held)
                return True, k
        # The controller: its law at an update step, its held command in between.
        error = tracking_error(seam[0], seam[1], seam[2], reference[0], reference[1], reference[2])
        if update:
            if external:
                cmd = (command_in[0], command_in[1], command_in[2], command_in[3])
            else:
                cmd, seam, pp_tau, pp_vf, pp_wf = compiled_law(
                    ref,
                    t,
                    k,
                    period * dt,
                    reference,
                    seam,
                    error,
                    z[5],
                    gains,
                    sim.mode,
                    (v_axis, w_axis, gain, v_floor),
                    (pp_tau, pp_vf, pp_wf),
                    pursuit,
                    lqr,
                )
            held = (cmd[0], cmd[1], cmd[2], cmd[3], t)
            e_held = error[0]
        else:
            cmd = _held(held, t, gains.hold)
        if sim.mode == DYNAMIC:
            tau_r, tau_l = torque_law(
                cmd[0], cmd[1], cmd[2], cmd[3], seam[3], seam[4], robot, gains.c4, gains.c5
            )
            cut_r, cut_l = saturate_torques(tau_r, tau_l, robot.torque_limit)
            if actuated:
                r, l = robot.wheel_radius, robot.half_track
                app_r, app_l, saturated = actuate(
                    actuator,
                    act_delay,
                    act_lag,
                    k,
                    tau_r,
                    tau_l,
                    (z[3] + l * z[4]) / r,
                    (z[3] - l * z[4]) / r,
                    dt,
                )
            else:
                app_r, app_l = cut_r, cut_l
                saturated = cut_r != tau_r or cut_l != tau_l
            drive = (tau_r, tau_l, 1.0 if saturated else 0.0, 1.0 if update else 0.0)
        else:
            cut_r, cut_l, app_r, app_l = math.nan, math.nan, math.nan, math.nan
            drive = (math.nan, math.nan, math.nan, 1.0 if update else 0.0)
            # The unicycle moves at the command (see closed_loop_rhs).
            z = (z[0], z[1], z[2], cmd[0], cmd[1], z[5])
        command = (cmd[0], cmd[1], cmd[2], cmd[3], app_r, app_l)
        tau[0] = cut_r
        tau[1] = cut_l
        if refilter:
            tau_hist[k % tau_hist.shape[0], 0] = cut_r
            tau_hist[k % tau_hist.shape[0], 1] = cut_l
        pose_reading = (
            (z_pose[0], z_pose[1], z_pose[2]) if got_pose else (math.nan, math.nan, math.nan)
        )
        twist_reading = (z_twist[0], z_twist[1]) if got_twist else (math.nan, math.nan)
        nees = math.nan
        nees_twist = math.nan
        variances = (0.0, 0.0, 0.0, 0.0, 0.0)
        if filtering:
            nees = pose_nees(z[0], z[1], z[2], pose_hat, pose_cov)
            if use_kf:
                nees_twist = twist_nees(z[3], z[4], twist_hat, twist_cov)
            variances = (
                pose_cov[0, 0],
                pose_cov[1, 1],
                pose_cov[2, 2],
                twist_cov[0, 0] if use_kf else 0.0,
                twist_cov[1, 1] if use_kf else 0.0,
            )
        # keep = 1 (a single run's full record) needs no division.
        r = k if keep == 1 else (k // keep if keep > 0 and k % keep == 0 else scratch)
        _log_row(
            log,
            r,
            t,
            z,
            reference,
            _judge(filtering, z, reference, error, command, gains),
            command,
            seam,
            pose_reading + twist_reading,
            variances,
            (nees, nis, rejected, repairs),
            drive,
            (nees_twist, nis_twist, arrived, late, disorder, old),
        )
        log[r, C_BGH] = twist_hat[2] if filtering and use_kf and wheels_on else math.nan
        if online:
            metrics_add(acc, log, r, dt)
        if k == n:
            break
        # Plant step with the applied torque and the step's process noise held.
        draw_normals(noise, S_PROCESS, draw_process)
        a_v = accel_std[0] * draw_process[0, 0]
        a_w = accel_std[1] * draw_process[0, 1]
        if physics:
            x, y, th, v, w = mujoco_advance(
                plant, p_qpos, p_qvel, p_ctrl, p_xfrc, t, dt, app_r, app_l, a_v, a_w, robot, dist
            )
            moved = (x, y, th, v, w, z[5])
        else:
            moved = integrate_step(
                sim.integrator,
                t,
                z,
                dt,
                app_r,
                app_l,
                a_v,
                a_w,
                robot,
                gains,
                ref,
                dist,
                sim.mode,
            )
        z = _next_state(moved, z[5], e_held, dt, gains, sim.mode)
        if not _finite(z):
            _store(sz, z, law, (e_held, pp_tau, pp_vf, pp_wf), hold, held)
            return False, k + 1
    _store(sz, z, law, (e_held, pp_tau, pp_vf, pp_wf), hold, held)
    return False, n + 1


@njit(cache=True, forceinline=True)
def _store(sz, z, law, carried, hold, held):
    """Write the loop-carried scalars back into the state's arrays when a stretch ends.

    ``carried`` = (e_D of the last update, pure pursuit's τ_p, v_f, ω_f).
    """
    for i in range(6):
        sz[i] = z[i]
    for i in range(4):
        law[i] = carried[i]
    for i in range(5):
        hold[i] = held[i]


def run_loop(inputs, noise, log):
    """A whole run of a compiled law in one call: :func:`run_stretch` from t = 0.

    Parameters
    ----------
    inputs : LoopInputs
        The run's configuration, initial state and plant; ``gains.kind`` a compiled law.
    noise : ndarray of uint64, shape (len(STREAMS), 4)
        The run's streams as seeded (``neurotrack.lowering.kernel_inputs``).
    log : ndarray, shape (n_steps + 1, N_COLUMNS)
        Output, columns as ``neurotrack.layout.COLUMNS``; row k is t_k = k·dt.

    Returns
    -------
    int
        Rows written: ``n_steps + 1``, or fewer if the state became non-finite; 0 for a
        Python controller, which this loop cannot call (use ``neurotrack.simulate``).
    """
    # Python, not compiled: a compiled caller would compile run_stretch for every
    # combination of the features it might pass (and optimise the loop's code once more).
    state = initial_state(inputs, noise, 1, np.empty(0))
    stopped, k = run_stretch(inputs, log, state, 0, False, *stretch_arguments(inputs, state))
    return 0 if stopped else k


class LoopFeatures(NamedTuple):
    """The loop's optional features that a run, or all the runs of a command, use.

    Each is compiled only into the loops whose runs use it (:func:`run_stretch`). A command
    that runs several scenarios (a benchmark's controllers and cells, a sweep's grid, a
    study's cells) hands the union of theirs to every run (:meth:`union`), so that numba
    compiles one loop for all of them instead of one per combination, some 40-50 s each on
    a cold cache. A run's results do not depend on it: a feature the run does not use is
    skipped at run time (``tests/test_loop_features.py``).
    """

    replay: bool = False  # estimator.lag_handling = "refilter"
    pursuit: bool = False  # regulated pure pursuit
    lqr: bool = False  # the LQR law
    encoders: bool = False  # the encoders + gyro twist sensor
    resets: bool = False  # estimator.gate_reset > 0
    ekf: bool = False  # an EKF on the pose (estimator.kind = "ekf")

    def union(self, other: LoopFeatures | None) -> LoopFeatures:
        """The features that this or ``other`` (None: none) uses.

        Raises
        ------
        neurotrack.errors.InputError
            ``other`` is neither a LoopFeatures nor None (the ``features`` argument of
            ``simulate`` and ``simulate_batch``).
        """
        if other is None:
            return self
        if not isinstance(other, LoopFeatures):
            raise InputError(
                "features must be a neurotrack.loop.LoopFeatures (see "
                f"neurotrack.batch.loop_features) or None, got {type(other).__name__}"
            )
        return LoopFeatures(*(bool(a or b) for a, b in zip(self, other, strict=True)))

    def arguments(self) -> tuple:
        """The features as :func:`run_stretch` and ``neurotrack.batch.run_batch`` take them.

        Returns
        -------
        tuple of True or None, one per field
            True for each feature used, None for each not: numba prunes the code of a
            None argument, so a loop compiles only the features it is given.
        """
        return tuple(True if used else None for used in self)


def features_of(inputs) -> LoopFeatures:
    """The features a run uses.

    Parameters
    ----------
    inputs : LoopInputs

    Returns
    -------
    LoopFeatures
    """
    return LoopFeatures(
        replay=bool(inputs.est.lag_handling == LAG_REFILTER),
        pursuit=bool(inputs.gains.kind == PURE_PURSUIT),
        lqr=bool(inputs.gains.kind == LQR),
        encoders=bool(inputs.wheels.kind == ENCODERS_GYRO),
        resets=bool(inputs.est.gate_reset > 0),
        ekf=bool(inputs.est.kind == EKF),
    )


def feature_flags(inputs):
    """The ``pursuit, lqr, encoders, resets, ekf`` arguments of :func:`run_stretch` for a run.

    Parameters
    ----------
    inputs : LoopInputs

    Returns
    -------
    tuple of 5 (True or None)
        True for each of pure pursuit, the LQR law, the encoders + gyro sensor, the gate
        reset and the EKF that the run uses, else None.
    """
    return features_of(inputs).arguments()[1:]


def stretch_arguments(inputs, state, also: LoopFeatures | None = None):
    """The arguments of :func:`run_stretch` after ``resume`` for a run: ``priors`` (its
    kept priors and KF inputs with ``refilter``, else None), then :func:`feature_flags`.

    Parameters
    ----------
    inputs : LoopInputs
    state : LoopState
    also : LoopFeatures, optional
        Features to compile in as well (those of the command's other runs).

    Returns
    -------
    tuple
        (priors: tuple of ndarray or None, pursuit, lqr, encoders, resets, ekf: True or
        None).
        With ``also.replay`` and a run that does not refilter, ``priors`` is the run's
        (empty) priors: the loop compiled with the replay never reads them.
    """
    replay, *flags = features_of(inputs).union(also).arguments()
    priors = (state.prior, state.tau_history) if replay else None
    return (priors, *flags)
