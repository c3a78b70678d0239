"""Numbers that summarise a run: tracking accuracy, start-up jump, effort, settling."""

from __future__ import annotations

import math

import numpy as np

METRIC_UNITS = {
    "position_rmse": "m",
    "heading_rmse": "rad",
    "final_position_error": "m",
    "max_position_error": "m",
    "velocity_jump": "m/s",
    "angular_velocity_jump": "rad/s",
    "peak_v_cmd": "m/s",
    "peak_omega_cmd": "rad/s",
    "peak_torque": "N·m",
    "control_effort": "N²·m²·s",
    "settling_time": "s",
    "pose_estimate_rmse": "m",
    "pose_measurement_rmse": "m",
    "heading_estimate_rmse": "rad",
    "heading_measurement_rmse": "rad",
    "velocity_estimate_rmse": "m/s",
    "velocity_measurement_rmse": "m/s",
    "angular_velocity_estimate_rmse": "rad/s",
    "angular_velocity_measurement_rmse": "rad/s",
    "nees_mean": "—",
    "nis_mean": "—",
    "rejected_readings": "count",
    "covariance_repairs": "count",
}
"""Every metric of :func:`compute_metrics` with its unit."""


def _max_jump(cmd: np.ndarray, initial: float) -> float:
    return float(np.max(np.abs(np.diff(cmd, prepend=initial))))


def _rms(values: np.ndarray) -> float | None:
    """Root mean square over the finite entries; None when there are none."""
    values = values[np.isfinite(values)]
    return float(math.sqrt(np.mean(values ** 2))) if values.size else None


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _nanmean(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.mean(values)) if values.size else None


def estimation_metrics(result) -> dict[str, float | None]:
    """Estimation accuracy and filter health of a run.

    RMS over all steps of the estimate's error against the truth (position error
    √(Δx² + Δy²), heading, v, ω), and over the readings that arrived of the reading's
    error against the truth at its arrival (what a controller fed the raw readings
    would see); ``nees_mean`` and ``nis_mean`` (mean NEES of the pose over all steps,
    mean NIS over the pose readings processed; None with the oracle);
    ``rejected_readings`` (χ² gate) and ``covariance_repairs`` (totals).
    """
    x, y, th = result["x"], result["y"], result["theta"]
    v, w = result["v"], result["omega"]
    return {
        "pose_estimate_rmse": _rms(np.hypot(x - result["x_hat"], y - result["y_hat"])),
        "pose_measurement_rmse": _rms(np.hypot(x - result["z_x"], y - result["z_y"])),
        "heading_estimate_rmse": _rms(_wrap(th - result["theta_hat"])),
        "heading_measurement_rmse": _rms(_wrap(th - result["z_theta"])),
        "velocity_estimate_rmse": _rms(v - result["v_hat"]),
        "velocity_measurement_rmse": _rms(v - result["z_v"]),
        "angular_velocity_estimate_rmse": _rms(w - result["omega_hat"]),
        "angular_velocity_measurement_rmse": _rms(w - result["z_omega"]),
        "nees_mean": _nanmean(result["nees"]),
        "nis_mean": _nanmean(result["nis"]),
        "rejected_readings": int(np.sum(result["rejected"])),
        "covariance_repairs": int(np.sum(result["repairs"])),
    }


def compute_metrics(result) -> dict[str, float | None]:
    """Summary metrics of a run.

    Parameters
    ----------
    result : neurotrack.result.Result

    Returns
    -------
    dict
        ``position_rmse`` and ``heading_rmse`` (root mean square over all rows of
        √(e_D² + e_L²) and e_θ), ``final_position_error``, ``max_position_error``;
        ``velocity_jump`` = max_k |v_cmd[k] - v_cmd[k-1]| with v_cmd[-1] the robot's
        initial v, ``angular_velocity_jump`` the same for ω; ``peak_v_cmd``,
        ``peak_omega_cmd`` (max |command|); ``peak_torque`` (max over both wheels of
        |τ|) and ``control_effort`` = ∫ τ_R² + τ_L² dt (the torques are held over each
        step, so the integral is the sum over the steps applied), both ``None`` in the
        kinematic mode; ``settling_time``: the first time after which the position error
        stays at or below ``metrics.settling_tolerance`` (``None`` if it never does).
        Then the estimation metrics of :func:`estimation_metrics`.  Units in
        :data:`METRIC_UNITS`.
    """
    scenario = result.scenario
    pos_err = np.hypot(result["e_d"], result["e_l"])
    e_th = result["e_theta"]
    t = result.t
    v0, w0 = scenario.initial.twist
    tau = np.stack([result["tau_r"], result["tau_l"]], axis=1)
    kinematic = bool(np.all(np.isnan(tau)))
    if kinematic:
        peak_torque = effort = None
    else:
        peak_torque = float(np.max(np.abs(tau)))
        effort = float(np.sum(tau[:-1] ** 2) * scenario.sim.dt)
    above = np.nonzero(pos_err > scenario.metrics.settling_tolerance)[0]
    if above.size == 0:
        settling = 0.0
    elif above[-1] == pos_err.size - 1:
        settling = None
    else:
        settling = float(t[above[-1] + 1])
    out = {
        "position_rmse": float(math.sqrt(np.mean(pos_err ** 2))),
        "heading_rmse": float(math.sqrt(np.mean(e_th ** 2))),
        "final_position_error": float(pos_err[-1]),
        "max_position_error": float(np.max(pos_err)),
        "velocity_jump": _max_jump(result["v_cmd"], float(v0)),
        "angular_velocity_jump": _max_jump(result["omega_cmd"], float(w0)),
        "peak_v_cmd": float(np.max(np.abs(result["v_cmd"]))),
        "peak_omega_cmd": float(np.max(np.abs(result["omega_cmd"]))),
        "peak_torque": peak_torque,
        "control_effort": effort,
        "settling_time": settling,
    }
    out.update(estimation_metrics(result))
    return out
