"""Numbers that summarise a run: tracking accuracy, start-up jump, effort, settling, the
estimators' accuracy and health, and the figures users of other trackers report (cross- and
along-track error, IAE, command jerk, torque saturation).

One compiled implementation serves both a single run and every robot of a batch, so the
two cannot disagree: an accumulator (:func:`metrics_start`, :func:`metrics_add` per row,
:func:`metrics_finish`).  :func:`metric_vector` runs it over a record
(:meth:`neurotrack.result.Result.metrics`); the compiled loop runs it on each row as it
writes it, so a batch robot (``neurotrack.batch``) keeps no record.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.layout import (
    C_ARR,
    C_ED,
    C_EL,
    C_ETH,
    C_LATE,
    C_NEES,
    C_NEES_TW,
    C_NIS,
    C_OLD,
    C_OOO,
    C_REJ,
    C_REP,
    C_SAT,
    C_T,
    C_TH,
    C_THH,
    C_THR,
    C_TL,
    C_TR,
    C_V,
    C_VC,
    C_VH,
    C_W,
    C_WC,
    C_WH,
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
    COUNT_METRICS,
    M_ALONG_TRACK_RMSE,
    M_ANGULAR_VELOCITY_JUMP,
    M_CONTROL_EFFORT,
    M_COVARIANCE_REPAIRS,
    M_CROSS_TRACK_MAX,
    M_CROSS_TRACK_RMSE,
    M_FINAL_POSITION_ERROR,
    M_HEADING_RMSE,
    M_LATE_SHARE,
    M_MAX_POSITION_ERROR,
    M_NEES_MEAN,
    M_NIS_MEAN,
    M_OUT_OF_ORDER_SHARE,
    M_PEAK_OMEGA_CMD,
    M_PEAK_TORQUE,
    M_PEAK_V_CMD,
    M_POSE_ESTIMATE_RMSE,
    M_POSITION_IAE,
    M_POSITION_RMSE,
    M_REJECTED_READINGS,
    M_SETTLING_TIME,
    M_TOO_OLD_READINGS,
    M_TORQUE_SATURATION_FRACTION,
    M_TWIST_NEES_MEAN,
    M_V_CMD_JERK_RMS,
    M_VELOCITY_JUMP,
    METRIC_NAMES,
    METRIC_UNITS,
    N_METRICS,
)

__all__ = [
    "COUNT_METRICS",
    "METRIC_NAMES",
    "METRIC_UNITS",
    "N_ACCUMULATOR",
    "N_METRICS",
    "compute_metrics",
    "metric_vector",
    "metrics_add",
    "metrics_dict",
    "metrics_finish",
    "metrics_start",
]

# The estimation errors accumulated per row, in the order of their metrics from
# M_POSE_ESTIMATE_RMSE on: (position, heading, v, ω) × (estimate, reading).
_ESTIMATION_METRICS = (
    "pose_estimate_rmse", "pose_measurement_rmse",
    "heading_estimate_rmse", "heading_measurement_rmse",
    "velocity_estimate_rmse", "velocity_measurement_rmse",
    "angular_velocity_estimate_rmse", "angular_velocity_measurement_rmse",
)  # fmt: skip
_N_ESTIMATION = len(_ESTIMATION_METRICS)
if METRIC_NAMES[M_POSE_ESTIMATE_RMSE : M_POSE_ESTIMATE_RMSE + _N_ESTIMATION] != _ESTIMATION_METRICS:
    raise ImportError("neurotrack.layout.METRIC_UNITS: the estimation metrics must stay adjacent")


@njit(cache=True, forceinline=True)
def _mean_square(sum_sq, count):
    return math.sqrt(sum_sq / count) if count > 0 else math.nan


# The accumulator: the running sums of one run, one slot each (``A_…``), then the eight
# estimation errors' sums and counts.  A row's torque effort and saturation are added when
# the next row arrives, since the last row's torque is never applied.
(
    A_ROWS, A_SUM_POS, A_SUM_TH, A_MAX_POS, A_SUM_ABS_POS, A_FIRST_POS, A_LAST_POS,
    A_SUM_CT, A_SUM_AT, A_MAX_CT, A_SUM_JERK, A_V_BACK1, A_V_BACK2,
    A_PREV_V, A_PREV_W, A_JUMP_V, A_JUMP_W, A_PEAK_V, A_PEAK_W,
    A_PEAK_TAU, A_TORQUE_NAN, A_EFFORT, A_EFFORT_DUE, A_SATURATED, A_SATURATED_NAN,
    A_SATURATED_DUE, A_ABOVE, A_EVER_ABOVE, A_SETTLED_AT, A_TOLERANCE,
    A_NEES_SUM, A_NEES_N, A_NIS_SUM, A_NIS_N, A_REJECTED, A_REPAIRS,
    A_TWIST_NEES_SUM, A_TWIST_NEES_N, A_ARRIVED, A_LATE, A_DISORDER, A_OLD,
    A_ESTIMATION,
) = range(43)  # fmt: skip
N_ACCUMULATOR = A_ESTIMATION + 2 * _N_ESTIMATION
"""Slots of a metrics accumulator (:func:`metrics_start`)."""


@njit(cache=True, forceinline=False)
def metrics_start(acc, v0, w0, settling_tolerance):
    """Reset a metrics accumulator for a new run.

    Parameters
    ----------
    acc : ndarray, shape (N_ACCUMULATOR,)
        The accumulator, overwritten.
    v0, w0 : float
        The robot's initial twist, m/s, rad/s (the start-up jump is taken from it).
    settling_tolerance : float
        m.
    """
    acc[:] = 0.0
    acc[A_PREV_V] = v0
    acc[A_PREV_W] = w0
    acc[A_TOLERANCE] = settling_tolerance
    acc[A_EFFORT_DUE] = math.nan
    acc[A_SATURATED_DUE] = math.nan


@njit(cache=True, forceinline=True)
def metrics_add(acc, log, k, dt):
    """Add row k of a record to a metrics accumulator (see :func:`metric_vector`).

    The one per-row step of every metric: :func:`metric_vector` calls it on each row of a
    record, and the compiled loop on each row as it writes it, so a batch robot needs no
    log for its metrics and equals its single run bit for bit.

    Parameters
    ----------
    acc : ndarray, shape (N_ACCUMULATOR,)
        From :func:`metrics_start`; updated in place.
    log : ndarray, shape (R, len(COLUMNS))
        Holds the row.
    k : int
        Its index in ``log``.
    dt : float
        Step, s.
    """
    row = log[k]
    n = acc[A_ROWS]
    x, y, th, v, w = row[C_X], row[C_Y], row[C_TH], row[C_V], row[C_W]
    pos = math.hypot(row[C_ED], row[C_EL])
    acc[A_SUM_POS] += pos * pos
    acc[A_SUM_TH] += row[C_ETH] * row[C_ETH]
    acc[A_MAX_POS] = max(acc[A_MAX_POS], pos)
    acc[A_SUM_ABS_POS] += pos
    if n == 0:
        acc[A_FIRST_POS] = pos
    acc[A_LAST_POS] = pos
    e_x, e_y = row[C_XR] - x, row[C_YR] - y
    c, s = math.cos(row[C_THR]), math.sin(row[C_THR])
    e_at = c * e_x + s * e_y
    e_ct = -s * e_x + c * e_y
    acc[A_SUM_AT] += e_at * e_at
    acc[A_SUM_CT] += e_ct * e_ct
    acc[A_MAX_CT] = max(acc[A_MAX_CT], abs(e_ct))
    # The second difference centred on the previous row, so one pass keeps two rows back.
    v_cmd, w_cmd = row[C_VC], row[C_WC]
    if n >= 2:
        d2 = v_cmd - 2.0 * acc[A_V_BACK1] + acc[A_V_BACK2]
        acc[A_SUM_JERK] += d2 * d2
    acc[A_V_BACK2], acc[A_V_BACK1] = acc[A_V_BACK1], v_cmd
    # Settling: the time of the row after the last one above the tolerance.
    if acc[A_ABOVE] > 0.0:
        acc[A_SETTLED_AT] = row[C_T]
    above = pos > acc[A_TOLERANCE]
    acc[A_ABOVE] = 1.0 if above else 0.0
    if above:
        acc[A_EVER_ABOVE] = 1.0
    acc[A_JUMP_V] = max(acc[A_JUMP_V], abs(v_cmd - acc[A_PREV_V]))
    acc[A_JUMP_W] = max(acc[A_JUMP_W], abs(w_cmd - acc[A_PREV_W]))
    acc[A_PREV_V], acc[A_PREV_W] = v_cmd, w_cmd
    acc[A_PEAK_V] = max(acc[A_PEAK_V], abs(v_cmd))
    acc[A_PEAK_W] = max(acc[A_PEAK_W], abs(w_cmd))
    # The previous row's torque was applied, since this row follows it.
    if not math.isnan(acc[A_EFFORT_DUE]):
        acc[A_EFFORT] += acc[A_EFFORT_DUE]
    if n > 0:
        if math.isnan(acc[A_SATURATED_DUE]):
            acc[A_SATURATED_NAN] = 1.0
        else:
            acc[A_SATURATED] += acc[A_SATURATED_DUE]
    tr, tl = row[C_TR], row[C_TL]
    acc[A_EFFORT_DUE] = math.nan
    if math.isnan(tr) or math.isnan(tl):
        acc[A_TORQUE_NAN] = 1.0
    else:
        acc[A_PEAK_TAU] = max(acc[A_PEAK_TAU], abs(tr), abs(tl))
        acc[A_EFFORT_DUE] = (tr * tr + tl * tl) * dt
    acc[A_SATURATED_DUE] = row[C_SAT]
    errors = (
        math.hypot(x - row[C_XH], y - row[C_YH]),
        math.hypot(x - row[C_ZX], y - row[C_ZY]),
        wrap_angle(th - row[C_THH]),
        wrap_angle(th - row[C_ZTH]),
        v - row[C_VH],
        v - row[C_ZV],
        w - row[C_WH],
        w - row[C_ZW],
    )
    for j in range(_N_ESTIMATION):
        e = errors[j]
        if math.isfinite(e):
            acc[A_ESTIMATION + j] += e * e
            acc[A_ESTIMATION + _N_ESTIMATION + j] += 1.0
    if math.isfinite(row[C_NEES]):
        acc[A_NEES_SUM] += row[C_NEES]
        acc[A_NEES_N] += 1.0
    if math.isfinite(row[C_NIS]):
        acc[A_NIS_SUM] += row[C_NIS]
        acc[A_NIS_N] += 1.0
    acc[A_REJECTED] += row[C_REJ]
    acc[A_REPAIRS] += row[C_REP]
    if math.isfinite(row[C_NEES_TW]):
        acc[A_TWIST_NEES_SUM] += row[C_NEES_TW]
        acc[A_TWIST_NEES_N] += 1.0
    acc[A_ARRIVED] += row[C_ARR]
    acc[A_LATE] += row[C_LATE]
    acc[A_DISORDER] += row[C_OOO]
    acc[A_OLD] += row[C_OLD]
    acc[A_ROWS] = n + 1.0


@njit(cache=True, forceinline=False)
def metrics_finish(acc, dt, out):
    """The metrics of the rows added to an accumulator, in the order of :data:`METRIC_NAMES`.

    Parameters
    ----------
    acc : ndarray, shape (N_ACCUMULATOR,)
        At least one row added (:func:`metrics_add`).
    dt : float
        Step, s.
    out : ndarray, shape (N_METRICS,)
        Receives the metrics (see :func:`metric_vector`).
    """
    n = acc[A_ROWS]
    torque_nan = acc[A_TORQUE_NAN] > 0.0
    out[M_POSITION_RMSE] = math.sqrt(acc[A_SUM_POS] / n)
    out[M_HEADING_RMSE] = math.sqrt(acc[A_SUM_TH] / n)
    out[M_FINAL_POSITION_ERROR] = acc[A_LAST_POS]
    out[M_MAX_POSITION_ERROR] = acc[A_MAX_POS]
    out[M_VELOCITY_JUMP] = acc[A_JUMP_V]
    out[M_ANGULAR_VELOCITY_JUMP] = acc[A_JUMP_W]
    out[M_PEAK_V_CMD] = acc[A_PEAK_V]
    out[M_PEAK_OMEGA_CMD] = acc[A_PEAK_W]
    out[M_PEAK_TORQUE] = math.nan if torque_nan else acc[A_PEAK_TAU]
    out[M_CONTROL_EFFORT] = math.nan if torque_nan else acc[A_EFFORT]
    if acc[A_EVER_ABOVE] == 0.0:
        out[M_SETTLING_TIME] = 0.0
    elif acc[A_ABOVE] > 0.0:
        out[M_SETTLING_TIME] = math.nan
    else:
        out[M_SETTLING_TIME] = acc[A_SETTLED_AT]
    for j in range(_N_ESTIMATION):
        out[M_POSE_ESTIMATE_RMSE + j] = _mean_square(
            acc[A_ESTIMATION + j], acc[A_ESTIMATION + _N_ESTIMATION + j]
        )
    nees_n, nis_n, twist_n = acc[A_NEES_N], acc[A_NIS_N], acc[A_TWIST_NEES_N]
    out[M_NEES_MEAN] = acc[A_NEES_SUM] / nees_n if nees_n > 0 else math.nan
    out[M_NIS_MEAN] = acc[A_NIS_SUM] / nis_n if nis_n > 0 else math.nan
    out[M_REJECTED_READINGS] = acc[A_REJECTED]
    out[M_COVARIANCE_REPAIRS] = acc[A_REPAIRS]
    out[M_CROSS_TRACK_RMSE] = math.sqrt(acc[A_SUM_CT] / n)
    out[M_CROSS_TRACK_MAX] = acc[A_MAX_CT]
    out[M_ALONG_TRACK_RMSE] = math.sqrt(acc[A_SUM_AT] / n)
    # Trapezoid rule: every row weighs dt but the first and the last, dt/2.
    out[M_POSITION_IAE] = dt * (acc[A_SUM_ABS_POS] - 0.5 * (acc[A_FIRST_POS] + acc[A_LAST_POS]))
    out[M_V_CMD_JERK_RMS] = math.sqrt(acc[A_SUM_JERK] / (n - 2)) / (dt * dt) if n >= 3 else math.nan
    saturated_nan = acc[A_SATURATED_NAN] > 0.0
    out[M_TORQUE_SATURATION_FRACTION] = (
        math.nan if saturated_nan or n < 2 else acc[A_SATURATED] / (n - 1)
    )
    out[M_TWIST_NEES_MEAN] = acc[A_TWIST_NEES_SUM] / twist_n if twist_n > 0 else math.nan
    # NaN counts (a record of an earlier release, or a replay's unknown stamps) give NaN.
    arrived = acc[A_ARRIVED]
    out[M_LATE_SHARE] = acc[A_LATE] / arrived if arrived > 0 else math.nan
    out[M_OUT_OF_ORDER_SHARE] = acc[A_DISORDER] / arrived if arrived > 0 else math.nan
    out[M_TOO_OLD_READINGS] = acc[A_OLD]


@njit(cache=True, forceinline=False)
def metric_vector(log, dt, v0, w0, settling_tolerance, out):
    """Every metric of a run, in the order of :data:`METRIC_NAMES`; NaN where undefined.

    - ``position_rmse``, ``heading_rmse``: root mean square over all rows of the true
      position error √(e_D² + e_L²) and of e_θ; ``final_position_error``,
      ``max_position_error``.
    - ``velocity_jump`` = max_k |v_cmd[k] - v_cmd[k-1]| with v_cmd[-1] = v0 (the robot's
      initial v); ``angular_velocity_jump`` the same for ω with w0.
    - ``peak_v_cmd``, ``peak_omega_cmd``: max |command|; ``peak_torque``: max over both
      wheels of |τ|; ``control_effort`` = ∫ τ_R² + τ_L² dt, the sum over the steps applied
      (the torque is held over each step, the last row's is never applied); both NaN in
      the kinematic mode, whose torques are NaN.
    - ``settling_time``: the first time after which the position error stays at or below
      ``settling_tolerance``; NaN if it never does.
    - Estimation: RMS over all rows of the estimate's error against the truth (position
      √(Δx² + Δy²), heading wrapped, v, ω); RMS over the readings that arrived of their
      error against the truth at arrival; mean NEES over the rows where it is defined,
      mean NIS over the pose readings processed; totals of rejected readings and of
      covariance repairs.
    - ``cross_track_rmse``, ``cross_track_max``, ``along_track_rmse``: the position error
      e_x = x_ref − x, e_y = y_ref − y split in the reference's frame,
      e_at = cos θ_d e_x + sin θ_d e_y (along the path, positive when the robot lags) and
      e_ct = −sin θ_d e_x + cos θ_d e_y (lateral, positive when the path is on the robot's
      left); RMS over all rows and max |e_ct|. The reference's frame, not the robot's of
      (33), so that a heading error does not turn a lag into a lateral error;
      e_ct² + e_at² = e_D² + e_L², and e_ct = e_L + O(e_θ).
    - ``position_iae`` = ∫ √(e_D² + e_L²) dt by the trapezoid rule over the rows, m·s.
    - ``v_cmd_jerk_rms``: RMS over k = 1 … T−2 of the second difference
      (v_cmd[k+1] − 2 v_cmd[k] + v_cmd[k−1])/dt²; NaN with fewer than 3 rows. The
      start-up jump is ``velocity_jump``'s: the first difference is not taken from v0.
    - ``torque_saturation_fraction``: the mean of the column ``saturated`` (0/1) over the
      steps applied (rows 0 … T−2); NaN in the kinematic mode, whose ``saturated`` is NaN.
    - ``twist_nees_mean``: mean of ``nees_twist`` over the rows where it is defined.
    - ``late_share``, ``out_of_order_share``: the readings that arrived late (after their
      stamp step) or out of order, over all that arrived (NaN if none did, or if the
      record does not have the counts); ``too_old_readings``: readings dropped as older
      than the filter history.

    Parameters
    ----------
    log : ndarray, shape (T, len(COLUMNS))
        A run's record (``Result.data``).
    dt : float
        Step, s.
    v0, w0 : float
        The robot's initial twist, m/s, rad/s.
    settling_tolerance : float
        m.
    out : ndarray, shape (N_METRICS,)
        Receives the metrics.

    The rows go through :func:`metrics_add` one by one, the step the compiled loop takes
    on each row it writes (``neurotrack.batch``), then :func:`metrics_finish`.
    """
    acc = np.empty(N_ACCUMULATOR)
    metrics_start(acc, v0, w0, settling_tolerance)
    for k in range(log.shape[0]):
        metrics_add(acc, log, k, dt)
    metrics_finish(acc, dt, out)


def metrics_dict(values: np.ndarray) -> dict[str, float | int | None]:
    """A metric vector as a dict: NaN becomes ``None``, counts become ``int``."""
    out: dict[str, float | int | None] = {}
    for name, value in zip(METRIC_NAMES, values, strict=False):
        value = float(value)
        if math.isnan(value):
            out[name] = None
        elif name in COUNT_METRICS:
            out[name] = int(value)
        else:
            out[name] = value
    return out


def compute_metrics(result) -> dict[str, float | int | None]:
    """Summary metrics of a run, named as :data:`METRIC_NAMES` (see :func:`metric_vector`).

    Parameters
    ----------
    result : neurotrack.result.Result

    Returns
    -------
    dict
        Metric name to value; ``None`` where a metric is undefined (torques of the
        kinematic mode, a run that never settles, NEES with the oracle, no readings).
    """
    scenario = result.scenario
    v0, w0 = scenario.initial.twist
    out = np.empty(N_METRICS)
    metric_vector(
        np.ascontiguousarray(result.data),
        float(scenario.sim.dt),
        float(v0),
        float(w0),
        float(scenario.metrics.settling_tolerance),
        out,
    )
    return metrics_dict(out)
