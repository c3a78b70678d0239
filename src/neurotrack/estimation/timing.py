"""Readings on their way to the filters: latency, jitter, late and out-of-order arrival.

A sensor takes a reading at its stamp step j (``j % period == 0``); the reading reaches the
filters ``latency + jitter_j`` steps later, ``jitter_j`` uniform on {0, …, ``jitter``}
(``neurotrack.sensors.SensorParams``).  Taken readings wait in a ring buffer, one row per
stamp, until they arrive.  ``estimator.lag_handling`` says what the filters do with a
reading that arrives after its stamp:

- ``ignore``: it is fused when it arrives, as if it were current (the report's filters);
- ``refilter``: the filters go back to their prior at the reading's stamp, fuse it there,
  and re-run the predictions and every reading that has arrived since, up to the current
  step (robot_localization's ``smooth_lagged_data``).  The priors and the KF's inputs of
  the last ``history`` steps are kept; a reading older than that is dropped and counted
  (``too_old``), because the filters can no longer place it where it belongs.

The filter steps — :func:`predict_filters`, :func:`fuse_twist`, :func:`fuse_pose` — are the
ones the loop, the replay and :class:`neurotrack.tracker.Tracker` all call, so the order
of the kernels exists once.

Gate reset: with a χ² gate, a filter that has become over-confident rejects every good
reading and never recovers (its covariance grows only by its process noise).  With
``estimator.gate_reset = n``, the n-th consecutive rejected reading of a sensor is fused
anyway, with the filter's covariance first grown by its initial covariance (the user's
statement of how wrong the estimate may be at the start).

Buffer rows (:data:`BUFFER_WIDTH` columns): [stamp, arrival step, state, value …], state
:data:`EMPTY`, :data:`PENDING` (taken, on its way), :data:`ARRIVED` or :data:`FORCED`
(arrived and fused through a gate reset; a replay fuses it the same way), or
:data:`ARRIVING` while the step it arrives at fuses it for the first time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.estimation.ekf import ekf_predict
from neurotrack.estimation.kalman import identity_update, kf_predict_drag, kf_update
from neurotrack.estimation.linalg import copy_matrix, copy_vector
from neurotrack.estimation.pose_model import ANGLE, input_noise_cov, motion_input
from neurotrack.estimation.unscented import ukf_predict, ukf_update
from neurotrack.estimation.wheel_kf import fuse_wheels, wheel_kf_predict
from neurotrack.params import (
    ENCODERS_GYRO,
    LAG_REFILTER,
    WF_BIAS0_VAR,
    WF_BIAS_Q,
    WF_GATE,
    WF_KIND,
)
from neurotrack.sensors import sensor_reading

EMPTY, PENDING, ARRIVED, FORCED, ARRIVING = 0.0, 1.0, 2.0, 3.0, 4.0
"""States of a buffered reading (``ARRIVING``: arrived at this step, not fused yet)."""

B_STAMP, B_ARRIVAL, B_STATE, B_VALUE = 0, 1, 2, 3
"""Columns of a buffer row: its stamp step, arrival step, state, then the reading."""

BUFFER_WIDTH = 6
"""Columns of a buffer row (three values: the pose reading's size)."""

T_LATEST_TWIST, T_LATEST_POSE, T_REJECTED_TWIST, T_REJECTED_POSE = 0, 1, 2, 3
"""Entries of the timing state: the latest stamp arrived per sensor (−1 before any), and
the number of consecutive rejected readings per sensor."""


@njit(cache=True, forceinline=True)
def ring(i, b):
    """The row of stamp ``i`` (>= 0) in a ring of ``b`` rows, ``i % b``.

    A sensor without latency has a ring of one row, and then no integer division is made
    (some 30 cycles each, several a step).
    """
    return 0 if b == 1 else i % b


@njit(cache=True, forceinline=False)
def buffer_rows(max_delay, history, lag_handling):
    """Rows of a reading buffer and of the filter history, from the steps they must span.

    Parameters
    ----------
    max_delay : int
        Largest latency + jitter of the two sensors, steps.
    history : int
        ``estimator.history`` in steps (used with ``refilter`` only).
    lag_handling : int
        ``LAG_IGNORE`` or ``LAG_REFILTER``.

    Returns
    -------
    int
        A reading waits at most ``max_delay`` steps, so that many rows + 1 never reuse a
        pending row; a replay reaches back ``history`` steps.
    """
    if lag_handling == LAG_REFILTER:
        return max(max_delay, history) + 1
    return max_delay + 1


@njit(cache=True, forceinline=False)
def new_buffers(max_delay, history, lag_handling, n_twist):
    """The arrays of the readings' way to the filters, empty, for a run or a tracker.

    Parameters
    ----------
    max_delay, history, lag_handling : int
        As for :func:`buffer_rows`.
    n_twist : int
        Size of the twist filter's state.

    Returns
    -------
    tuple of ndarray
        (twist buffer, pose buffer: shape (B, BUFFER_WIDTH); the filters' priors by step,
        shape (B, history_width) with ``refilter``, else (0, …); the KF's input torques by
        step, (B, 2) or (0, 2); the timing state, shape (4,), latest stamps −1).
    """
    rows = buffer_rows(max_delay, history, lag_handling)
    kept = rows if lag_handling == LAG_REFILTER else 0
    timing = np.zeros(4)
    timing[T_LATEST_TWIST] = -1.0
    timing[T_LATEST_POSE] = -1.0
    return (
        np.zeros((rows, BUFFER_WIDTH)),
        np.zeros((rows, BUFFER_WIDTH)),
        np.zeros((kept, history_width(n_twist))),
        np.zeros((kept, 2)),
        timing,
    )


@njit(cache=True, forceinline=True)
def take_reading(buf, k, params, truth, col, normal, faults, jitter, j):
    """Take the reading of step k, if one is due, and put it in the buffer to arrive later.

    Parameters
    ----------
    buf : ndarray, shape (B, BUFFER_WIDTH)
        The sensor's buffer; row ``k % B`` is overwritten.
    k : int
        The step, and the reading's stamp.
    params : SensorParams
    truth : ndarray, shape (1, 5)
        The true (x, y, θ, v, ω) at k.
    col : int
        First column of ``truth`` the sensor reads (0: pose, 3: twist).
    normal, faults : ndarray, shapes (R, d), (R, 2 + d)
        The sensor's noise and fault draws (``neurotrack.sensors.NoiseDraws``).
    jitter : ndarray, shape (R,) or (0,)
        Uniform [0, 1) draws for the latency jitter (empty without jitter).
    j : int
        The row of the draws for this reading: the loop's step draws (row 0), or a run's
        draws by stamp (k).

    Returns
    -------
    bool
        A reading was taken (False between readings and for a lost one).
    """
    if k % params.period != 0:
        return False
    row = buf[ring(k, buf.shape[0])]
    row[B_STATE] = EMPTY
    d = 3 if col == 0 else 2
    if not sensor_reading(truth, 0, col, params, normal, faults, j, row[B_VALUE : B_VALUE + d]):
        return False
    send(row, k, params, jitter, j)
    return True


@njit(cache=True, forceinline=True)
def send(row, k, params, jitter, j):
    """Put the reading of stamp k in ``row`` on its way: its arrival step is k + latency +
    its jitter (uniform on {0, …, ``params.jitter``} from the draw ``jitter[j]``)."""
    delay = params.latency
    if params.jitter > 0:
        delay += math.floor(jitter[j] * (params.jitter + 1))
    row[B_STAMP] = k
    row[B_ARRIVAL] = k + delay
    row[B_STATE] = PENDING


@njit(cache=True, forceinline=True)
def arrivals(buf, k, period, max_delay, stamps):
    """The readings that arrive at step k, in the order of their stamps.

    Parameters
    ----------
    buf : ndarray, shape (B, BUFFER_WIDTH)
    k : int
    period, max_delay : int
        The sensor's period and its largest latency + jitter, steps.
    stamps : ndarray of int64, shape (≥ max_delay // period + 1,)
        Receives the stamps.

    Returns
    -------
    int
        How many arrive.
    """
    b = buf.shape[0]
    if max_delay == 0:
        # Without latency or jitter only the reading of step k can arrive at k: the search
        # below, and its divisions, would find the same.
        if k % period != 0:
            return 0
        row = buf[ring(k, b)]
        if row[B_STATE] == PENDING and row[B_STAMP] == k and row[B_ARRIVAL] == k:
            stamps[0] = k
            return 1
        return 0
    n = 0
    first = k - max_delay
    if first < 0:
        first = 0
    first += (period - first % period) % period
    for j in range(first, k + 1, period):
        row = buf[j % b]
        if row[B_STATE] == PENDING and row[B_STAMP] == j and row[B_ARRIVAL] == k:
            stamps[n] = j
            n += 1
    return n


@njit(cache=True, forceinline=True)
def predict_filters(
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
):
    """One step of the filters' predict, k-1 → k, report eqs. (3), (4), (10)-(17), (43).

    The KF with the torque commanded over the step (38, 39); the pose filter (UKF or EKF)
    through ``est.motion_model`` with the KF's posterior [v̂, ω̂] at k-1 (with
    ``arc_trapezoid`` its mean with the KF's prior at k), its process noise from that
    input's error when ``adaptive_q``.

    Parameters
    ----------
    est : Estimator
    dt : float
        Step, s.
    use_kf, ukf, adaptive_q : bool
        A KF on the twist; a UKF (else an EKF) on the pose; process noise from the input.
    pose_hat, pose_cov, twist_hat, twist_cov : ndarray
        The posteriors at k-1, replaced by the priors at k.
    q_pose : ndarray, shape (3, 3)
        The pose process noise (rewritten when ``adaptive_q``).
    tau : ndarray, shape (2,)
        The torque the KF takes as its input over the step, N·m.
    work : tuple of ndarray
        Scratch: (pose, shape (3,); covariance, (3, 3); sigma points (7, 3) twice;
        (5, 3, 3)).
    encoders : bool or None
        None when the twist sensor is not the encoders + gyro (``est.wheel_filter``): its
        filter is then not compiled (numba prunes a branch on a None argument before
        typing it; the caller passes None down as an argument, not in a tuple).
    ekf : bool or None
        None when no run of the loop has an EKF on the pose (``est.kind``): the EKF is then
        not compiled, the same way.

    Returns
    -------
    int
        Covariance repairs of the UKF predict.
    """
    pose_new, pose_cov_new, sig, sig_f, work3 = work
    motion = est.motion_model
    v_in, w_in = twist_hat[0], twist_hat[1]
    if encoders is not None and use_kf and est.wheel_filter[WF_KIND] == ENCODERS_GYRO:
        # [v, ω, b_g]: the gyro bias held, its variance grown by the random walk's (no drag
        # model with this sensor: the scenario refuses one).
        q_bias = est.wheel_filter[WF_BIAS_Q]
        wheel_kf_predict(
            twist_hat, twist_cov, est.kf_b, tau, est.kf_q, q_bias, twist_hat, twist_cov
        )
    elif use_kf:
        kf_predict_drag(
            twist_hat, twist_cov, est.kf_b, tau, est.kf_q, est.kf_drag, est.kf_friction,
            twist_hat, twist_cov,
        )  # fmt: skip
    v_in, w_in = motion_input(motion, v_in, w_in, twist_hat)
    if adaptive_q:
        input_noise_cov(pose_hat[2], v_in, w_in, dt, motion, est.pose_q_input, est.pose_q, q_pose)
    repairs = 0
    if ekf is not None and not ukf:
        ekf_predict(
            pose_hat, pose_cov, v_in, w_in, dt, motion, q_pose, pose_new, pose_cov_new, work3
        )
    else:
        repairs += ukf_predict(
            pose_hat,
            pose_cov,
            v_in,
            w_in,
            dt,
            motion,
            q_pose,
            est.wm,
            est.wc,
            est.n_plus_lambda,
            pose_new,
            pose_cov_new,
            sig,
            sig_f,
            work3,
        )
    copy_vector(pose_hat, pose_new)
    copy_matrix(pose_cov, pose_cov_new)
    return repairs


@njit(cache=True, forceinline=True)
def fuse_twist(est, use_kf, twist_hat, twist_cov, reading, force, encoders, resets):
    """Fuse a [v, ω] reading: the KF update (5), (6), (40)-(42) gated on its NIS, or with
    no velocity filter the reading itself.

    Parameters
    ----------
    est : Estimator
    use_kf : bool
    twist_hat, twist_cov : ndarray, shapes (2,), (2, 2)
        Prior, replaced by the posterior.
    reading : ndarray, shape (≥ 2,)
        [v, ω], m/s, rad/s.
    force : bool
        A gate reset: if the gate rejects the reading, fuse it anyway with the covariance
        grown by the initial covariance.
    encoders, resets : bool or None
        None when the run has no encoders + gyro sensor, no gate reset
        (``estimator.gate_reset = 0``): that code is then not compiled (see
        :func:`predict_filters`).

    With the encoders + gyro sensor (``est.wheel_filter``) the reading is (ω̃_R, ω̃_L, g) and the
    state [v, ω, b_g] (``neurotrack.estimation.wheel_kf.fuse_wheels``, its 3-dof gate); a
    gate reset grows the [v, ω] block by the initial covariance and the bias's variance by
    its initial one.

    Returns
    -------
    tuple
        (NIS (NaN without a KF), accepted by the gate, fused through a reset).
    """
    if encoders is not None and est.wheel_filter[WF_KIND] == ENCODERS_GYRO:
        return _fuse_wheel_reading(est, use_kf, twist_hat, twist_cov, reading, force, resets)
    if not use_kf:
        twist_hat[0] = reading[0]
        twist_hat[1] = reading[1]
        return math.nan, True, False
    nis, ok = kf_update(
        twist_hat, twist_cov, reading, est.kf_r, est.gate_twist, twist_hat, twist_cov
    )
    if resets is None or ok or not force:
        return nis, ok, False
    _force_twist(est, twist_hat, twist_cov, reading)
    return nis, False, True


# The rare paths of the fusions (the encoders + gyro sensor, a gate reset) are ordinary
# calls (forceinline=False): the fusions are inlined into the loop and into the replay, and
# each inlined copy of a path is optimised again.
@njit(cache=True, forceinline=False)
def _fuse_wheel_reading(est, use_kf, twist_hat, twist_cov, reading, force, resets):
    """:func:`fuse_twist` with the encoders + gyro sensor (same arguments and result)."""
    model = est.wheel_filter
    nis, ok = fuse_wheels(model, use_kf, twist_hat, twist_cov, reading, model[WF_GATE])
    if resets is None or ok or not force:
        return nis, ok, False
    for i in range(2):
        for j in range(2):
            twist_cov[i, j] += est.twist_cov0[i, j]
    twist_cov[2, 2] += model[WF_BIAS0_VAR]
    fuse_wheels(model, use_kf, twist_hat, twist_cov, reading, math.inf)
    return nis, False, True


@njit(cache=True, forceinline=False)
def _force_twist(est, twist_hat, twist_cov, reading):
    """A gate reset of the [v, ω] KF: its covariance grown by the initial one, the reading
    fused ungated."""
    for i in range(2):
        for j in range(2):
            twist_cov[i, j] += est.twist_cov0[i, j]
    kf_update(twist_hat, twist_cov, reading, est.kf_r, math.inf, twist_hat, twist_cov)


@njit(cache=True, forceinline=True)
def fuse_pose(est, ukf, pose_hat, pose_cov, reading, force, work, resets, ekf):
    """Fuse a pose reading [x, y, θ]: the UKF update (18)-(24) or the EKF's (H = I), gated
    on its NIS.

    Parameters
    ----------
    est : Estimator
    ukf : bool
    pose_hat, pose_cov : ndarray, shapes (3,), (3, 3)
        Prior, replaced by the posterior.
    reading : ndarray, shape (3,)
        m, m, rad.
    force : bool
        A gate reset, as for :func:`fuse_twist`.
    work : tuple of ndarray
        As for :func:`predict_filters`.
    resets : bool or None
        As for :func:`fuse_twist`.
    ekf : bool or None
        As for :func:`predict_filters`.

    Returns
    -------
    tuple
        (NIS, accepted by the gate, fused through a reset, covariance repairs).
    """
    gate = est.gate_pose
    nis, ok, repairs = _pose_update(est, ukf, pose_hat, pose_cov, reading, gate, work, ekf)
    if resets is None or ok or not force:
        return nis, ok, False, repairs
    forced = _force_pose(est, ukf, pose_hat, pose_cov, reading, work, ekf)
    return nis, False, True, repairs + forced


@njit(cache=True, forceinline=False)
def _force_pose(est, ukf, pose_hat, pose_cov, reading, work, ekf):
    """A gate reset of the pose filter: its covariance grown by the initial one, the
    reading fused ungated; returns the covariance repairs."""
    for i in range(3):
        for j in range(3):
            pose_cov[i, j] += est.pose_cov0[i, j]
    _, _, repairs = _pose_update(est, ukf, pose_hat, pose_cov, reading, math.inf, work, ekf)
    return repairs


@njit(cache=True, forceinline=True)
def _pose_update(est, ukf, pose_hat, pose_cov, reading, gate, work, ekf):
    pose_new, pose_cov_new, sig, _, work3 = work
    repairs = 0
    if ekf is not None and not ukf:
        nis, ok = identity_update(
            pose_hat, pose_cov, reading, est.pose_r, ANGLE, gate, pose_new, pose_cov_new, work3
        )
    else:
        nis, ok, repairs = ukf_update(
            pose_hat,
            pose_cov,
            reading,
            est.pose_r,
            est.wm,
            est.wc,
            est.n_plus_lambda,
            gate,
            pose_new,
            pose_cov_new,
            sig,
            work3,
        )
    copy_vector(pose_hat, pose_new)
    copy_matrix(pose_cov, pose_cov_new)
    return nis, ok, repairs


@njit(cache=True, forceinline=False)
def save_prior(history, slot, pose_hat, pose_cov, twist_hat, twist_cov):
    """Keep the filters' priors of a step in row ``slot`` of ``history``."""
    row = history[slot]
    n = 0
    for i in range(3):
        row[n] = pose_hat[i]
        n += 1
    for i in range(3):
        for j in range(3):
            row[n] = pose_cov[i, j]
            n += 1
    for i in range(twist_hat.shape[0]):
        row[n] = twist_hat[i]
        n += 1
    for i in range(twist_hat.shape[0]):
        for j in range(twist_hat.shape[0]):
            row[n] = twist_cov[i, j]
            n += 1


@njit(cache=True, forceinline=False)
def restore_prior(history, slot, pose_hat, pose_cov, twist_hat, twist_cov):
    """Put back the priors :func:`save_prior` kept in row ``slot``."""
    row = history[slot]
    n = 0
    for i in range(3):
        pose_hat[i] = row[n]
        n += 1
    for i in range(3):
        for j in range(3):
            pose_cov[i, j] = row[n]
            n += 1
    for i in range(twist_hat.shape[0]):
        twist_hat[i] = row[n]
        n += 1
    for i in range(twist_hat.shape[0]):
        for j in range(twist_hat.shape[0]):
            twist_cov[i, j] = row[n]
            n += 1


@njit(cache=True, forceinline=False)
def history_width(n_twist):
    """Columns of a filter-history row: the pose mean and covariance, the twist mean and
    covariance (the process noise is recomputed by the replay's predictions)."""
    return 3 + 9 + n_twist + n_twist * n_twist


@njit(cache=True, forceinline=True)
def fuse_buffered(
    row, is_pose, est, use_kf, ukf, mean, cov, gate_reset, timing, work, encoders, resets, ekf
):
    """Fuse one arrived reading of a buffer, keeping its gate decision for replays.

    A reading fused for the first time (``ARRIVING``) counts: its NIS is returned, a
    rejection adds to the sensor's run of consecutive rejections, and a gate reset is due
    when that run reaches ``gate_reset``.  A reading fused again by a replay is gated again
    (the filter around it changed) and forced again if it was forced the first time.

    Parameters
    ----------
    row : ndarray, shape (BUFFER_WIDTH,)
        The buffer row.
    is_pose : bool
        A pose reading (else a twist reading).
    est : Estimator
    use_kf, ukf : bool
    mean, cov : ndarray
        The filter's prior, replaced by its posterior.
    gate_reset : int
        Consecutive rejections that force a reading in (0: never).
    timing : ndarray, shape (4,)
        The timing state (``T_…`` entries).
    work : tuple of ndarray
        As for :func:`predict_filters`.
    encoders, resets : bool or None
        As for :func:`fuse_twist` (with ``resets`` None, ``gate_reset`` must be 0).
    ekf : bool or None
        As for :func:`predict_filters`.

    Returns
    -------
    tuple
        (NIS of a first fusion, else NaN; 1 if a first fusion was rejected, else 0;
        covariance repairs).
    """
    state = row[B_STATE]
    new = state == ARRIVING
    run = T_REJECTED_POSE if is_pose else T_REJECTED_TWIST
    force = (gate_reset > 0 and timing[run] + 1.0 >= gate_reset) if new else state == FORCED
    value = row[B_VALUE:]
    repairs = 0
    if is_pose:
        nis, ok, forced, repairs = fuse_pose(est, ukf, mean, cov, value, force, work, resets, ekf)
    else:
        nis, ok, forced = fuse_twist(est, use_kf, mean, cov, value, force, encoders, resets)
    if not new:
        return math.nan, 0, repairs
    row[B_STATE] = FORCED if forced else ARRIVED
    if ok or forced:
        timing[run] = 0.0
        return nis, 0, repairs
    timing[run] += 1.0
    return nis, 1, repairs


@njit(cache=True, forceinline=True)
def fuse_stamp(
    m,
    twist_buf,
    pose_buf,
    est,
    use_kf,
    ukf,
    filters,
    gate_reset,
    timing,
    work,
    encoders,
    resets,
    ekf,
):
    """Fuse the readings stamped m that have arrived: the twist reading, then the pose's.

    Parameters
    ----------
    m : int
        The stamp.
    twist_buf, pose_buf : ndarray, shape (B, BUFFER_WIDTH)
    est, use_kf, ukf, gate_reset, timing, work, encoders, resets, ekf
        As for :func:`fuse_buffered`.
    filters : tuple of ndarray
        (pose mean, pose covariance, twist mean, twist covariance).

    Returns
    -------
    tuple
        (twist NIS, pose NIS (NaN unless fused for the first time), rejected, repairs).
    """
    pose_hat, pose_cov, twist_hat, twist_cov = filters
    nis_twist = math.nan
    nis_pose = math.nan
    rejected = 0
    repairs = 0
    row = twist_buf[m % twist_buf.shape[0]]
    if row[B_STAMP] == m and row[B_STATE] >= ARRIVED:
        nis_twist, rej, rep = fuse_buffered(
            row, False, est, use_kf, ukf, twist_hat, twist_cov, gate_reset, timing, work,
            encoders, resets, ekf,
        )  # fmt: skip
        rejected += rej
        repairs += rep
    row = pose_buf[m % pose_buf.shape[0]]
    if row[B_STAMP] == m and row[B_STATE] >= ARRIVED:
        nis_pose, rej, rep = fuse_buffered(
            row, True, est, use_kf, ukf, pose_hat, pose_cov, gate_reset, timing, work,
            encoders, resets, ekf,
        )  # fmt: skip
        rejected += rej
        repairs += rep
    return nis_twist, nis_pose, rejected, repairs


@njit(cache=True, forceinline=False)
def replay(
    first,
    k,
    est,
    dt,
    flags,
    buffers,
    filters,
    q_pose,
    gate_reset,
    timing,
    work,
    encoders,
    resets,
    ekf,
):
    """Run the filters again from their prior at step ``first`` to step k.

    At each step m the filters predict from m - 1 with the KF input of m - 1 (not at
    ``first``, whose prior is restored), keep their new prior, and fuse the readings
    stamped m that have arrived (:func:`fuse_stamp`).  With ``first == k`` this is the
    fusion of the readings of step k.

    Parameters
    ----------
    first, k : int
        Steps; the history must hold the prior of ``first`` (``k - first`` < its rows).
    est, dt, flags, buffers, filters, q_pose, gate_reset, timing, work, encoders, resets, ekf
        As for :func:`receive`.

    Returns
    -------
    tuple
        (twist NIS, pose NIS of the last readings fused for the first time, rejected,
        repairs).
    """
    use_kf, ukf, adaptive_q = flags
    twist_buf, pose_buf, prior, inputs = buffers
    pose_hat, pose_cov, twist_hat, twist_cov = filters
    nis_twist = math.nan
    nis_pose = math.nan
    rejected = 0
    repairs = 0
    b = prior.shape[0]
    if first < k:
        restore_prior(prior, first % b, pose_hat, pose_cov, twist_hat, twist_cov)
    for m in range(first, k + 1):
        if m > first:
            repairs += predict_filters(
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
                inputs[(m - 1) % b],
                work,
                encoders,
                ekf,
            )
            save_prior(prior, m % b, pose_hat, pose_cov, twist_hat, twist_cov)
        nt, npo, rej, rep = fuse_stamp(
            m, twist_buf, pose_buf, est, use_kf, ukf, filters, gate_reset, timing, work,
            encoders, resets, ekf,
        )  # fmt: skip
        nis_twist = nt if math.isfinite(nt) else nis_twist
        nis_pose = npo if math.isfinite(npo) else nis_pose
        rejected += rej
        repairs += rep
    return nis_twist, nis_pose, rejected, repairs


@njit(cache=True, forceinline=True)
def _note_arrivals(buf, k, n, stamps, latest, lag, history, out):
    """Mark the n readings arriving at k and count them; copy the last one into ``out``.

    Returns (earliest stamp kept, late, out of order, too old).
    """
    b = buf.shape[0]
    first = k
    late = 0
    disorder = 0
    old = 0
    for i in range(n):
        s = stamps[i]
        row = buf[s % b]
        if s < k:
            late += 1
        if s < latest[0]:
            disorder += 1
        else:
            latest[0] = s
        for c in range(out.shape[0]):
            out[c] = row[B_VALUE + c]
        if lag == LAG_REFILTER and k - s > history:
            row[B_STATE] = EMPTY
            old += 1
            continue
        row[B_STATE] = ARRIVING
        first = min(first, s)
    return first, late, disorder, old


@njit(cache=True, forceinline=True)
def receive(
    k,
    lag,
    history,
    gate_reset,
    filtering,
    est,
    dt,
    flags,
    sensors,
    buffers,
    priors,
    filters,
    q_pose,
    timing,
    stamps,
    readings,
    work,
    encoders,
    resets,
    ekf,
):
    """The readings that arrive at step k, fused as ``estimator.lag_handling`` says.

    ``ignore``: each is fused now, in the order of the stamps (twist readings first).
    ``refilter``: the filters go back to their prior at the earliest stamp arriving and
    run forward to k again, fusing at each step the readings of that stamp that have
    arrived by now (:func:`fuse_stamp`); the replay's priors replace the kept ones.  A
    reading older than ``history`` steps is dropped.

    Parameters
    ----------
    k : int
        The step; the filters hold their priors at k (and the history their priors up to k).
    lag, history, gate_reset : int
        ``LAG_IGNORE``/``LAG_REFILTER``; the history in steps; consecutive rejections before a
        gate reset (0: never).
    filtering : bool
        The filters run (else the readings are only counted and logged).
    est : Estimator
    dt : float
        Step, s.
    flags : tuple of bool
        (use_kf, ukf, adaptive_q), as for :func:`predict_filters`.
    sensors : tuple of SensorParams
        (twist, pose).
    buffers : tuple of ndarray
        (twist buffer, pose buffer).
    priors : tuple of ndarray or None
        (filter history (B, :func:`history_width`), the KF's inputs by step (B, 2)) with
        ``refilter``; None with ``ignore``, and then the replay is not compiled at all (numba
        prunes a branch on a None argument before typing it).
    filters : tuple of ndarray
        (pose mean, pose covariance, twist mean, twist covariance), priors → posteriors.
    q_pose : ndarray, shape (3, 3)
        The pose process noise (rewritten by a replay's predictions).
    timing : ndarray, shape (4,)
        The timing state (``T_…`` entries).
    stamps : ndarray of int64, shape (2, S)
        Scratch for the arriving stamps.
    readings : tuple of ndarray
        (twist, shape (2,); pose, shape (3,)): receive the last arriving reading of each.
    work : tuple of ndarray
        As for :func:`predict_filters`.
    encoders, resets, ekf : bool or None
        As for :func:`fuse_buffered`.

    Returns
    -------
    tuple
        (twist arrived, pose arrived, twist NIS, pose NIS, rejected, repairs, arrived,
        late, out of order, too old); the NIS of the last reading of each sensor fused
        for the first time, NaN for none.
    """
    twist_sensor, pose_sensor = sensors
    twist_buf, pose_buf = buffers[0], buffers[1]
    pose_hat, pose_cov, twist_hat, twist_cov = filters
    use_kf, ukf = flags[0], flags[1]
    twist_delay = twist_sensor.latency + twist_sensor.jitter
    pose_delay = pose_sensor.latency + pose_sensor.jitter
    n_twist = arrivals(twist_buf, k, twist_sensor.period, twist_delay, stamps[0])
    n_pose = arrivals(pose_buf, k, pose_sensor.period, pose_delay, stamps[1])
    first_t, late, disorder, old = _note_arrivals(
        twist_buf, k, n_twist, stamps[0], timing[T_LATEST_TWIST:], lag, history, readings[0]
    )
    first_p, late_p, disorder_p, old_p = _note_arrivals(
        pose_buf, k, n_pose, stamps[1], timing[T_LATEST_POSE:], lag, history, readings[1]
    )
    late += late_p
    disorder += disorder_p
    old += old_p
    nis_twist = math.nan
    nis_pose = math.nan
    rejected = 0
    repairs = 0
    first = min(first_t, first_p)
    if (
        priors is not None
        and filtering
        and lag == LAG_REFILTER
        and n_twist + n_pose > old
        and first < k
    ):
        nis_twist, nis_pose, rejected, repairs = replay(
            first,
            k,
            est,
            dt,
            flags,
            (twist_buf, pose_buf, priors[0], priors[1]),
            filters,
            q_pose,
            gate_reset,
            timing,
            work,
            encoders,
            resets,
            ekf,
        )
    elif filtering:
        # Also refilter's fusion when every reading arriving is of this step: replay(k, k)
        # would fuse the same rows in the same order.
        b = twist_buf.shape[0]
        for i in range(n_twist):
            row = twist_buf[ring(stamps[0, i], b)]
            if row[B_STATE] != ARRIVING:
                continue  # dropped as too old
            nis_twist, rej, _ = fuse_buffered(
                row, False, est, use_kf, ukf, twist_hat, twist_cov, gate_reset, timing, work,
                encoders, resets, ekf,
            )  # fmt: skip
            rejected += rej
        b = pose_buf.shape[0]
        for i in range(n_pose):
            row = pose_buf[ring(stamps[1, i], b)]
            if row[B_STATE] != ARRIVING:
                continue
            nis_pose, rej, rep = fuse_buffered(
                row, True, est, use_kf, ukf, pose_hat, pose_cov, gate_reset, timing, work,
                encoders, resets, ekf,
            )  # fmt: skip
            rejected += rej
            repairs += rep
    return (
        n_twist > 0,
        n_pose > 0,
        nis_twist,
        nis_pose,
        rejected,
        repairs,
        n_twist + n_pose,
        late,
        disorder,
        old,
    )
