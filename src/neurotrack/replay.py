"""A recorded run scored like a simulated one: a robot's readings through the Tracker.

:func:`replay` feeds timestamped twist and pose readings (from a ROS 2 bag,
:func:`neurotrack.io.bags.read_series`, or any source) to a :class:`neurotrack.Tracker` of
the scenario, step by step, and writes what the simulated loop logs into a run record
(:class:`neurotrack.result.Result`): the robot's true state from a ground-truth series, the
scenario's reference, the true tracking error and the Lyapunov terms (52, 59), the
controller's command, the estimate and its covariances, the readings, NEES and NIS.  The
record is a whole run of the scenario (``n_steps + 1`` rows), so the metrics, ``plot`` and
``animate`` take it as they take a simulated run.

Timing: a reading counts at the loop step nearest its *arrival* (the bag's log time), which
is when the simulated loop fuses a reading; the ground truth at step k is the last truth
message logged at or before t_k (held between messages).  A bag exported from a simulated
run (:func:`neurotrack.io.bags.write_bag`) therefore replays to that run's estimates and
commands bit for bit.

What a replay cannot know, it records as the Tracker gives it: the torques are the torque
law's within ``robot.torque_limit`` (the actuator chain is the robot's, not replayed), so
``tau_r``, ``tau_r_cmd`` (and their left twins) are the same and ``saturated`` marks a
torque at the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neurotrack.control.backstepping import lyapunov_v1
from neurotrack.control.torque import lyapunov_v2
from neurotrack.control.tracking_error import tracking_error
from neurotrack.errors import InputError
from neurotrack.layout import COLUMNS
from neurotrack.loop import initial_estimate, pose_nees, twist_nees
from neurotrack.lowering import kernel_inputs, reference_draws
from neurotrack.reference import reference_state
from neurotrack.result import Result
from neurotrack.scenario import Scenario, validate_scenario
from neurotrack.tracker import Tracker

NS = 1e-9
"""Seconds per nanosecond."""


@dataclass(frozen=True)
class Series:
    """Timestamped readings of one kind.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Arrival times, s since the reference's start, non-decreasing.
    values : ndarray, shape (n, m)
        (v, ω) for a twist, (x, y, θ) for a pose.
    stamps : ndarray, shape (n,), optional
        When each reading was taken, s (a message's ``header.stamp``); None: at arrival.
    """

    t: np.ndarray
    values: np.ndarray
    stamps: np.ndarray | None = None

    @classmethod
    def from_ns(
        cls,
        log_ns: np.ndarray,
        values: np.ndarray,
        start_ns: int = 0,
        stamp_ns: np.ndarray | None = None,
    ) -> Series:
        """From nanosecond log times (and header stamps) with ``start_ns`` as t = 0."""
        t = (np.asarray(log_ns, dtype=np.int64) - int(start_ns)) * NS
        stamps = None
        if stamp_ns is not None:
            stamps = (np.asarray(stamp_ns, dtype=np.int64) - int(start_ns)) * NS
        return cls(t, np.asarray(values, dtype=float), stamps)


def with_reference(scenario: Scenario, reference) -> Scenario:
    """The scenario with another ``[reference]`` section (a validated reference model)."""
    data = scenario.model_dump()
    data["reference"] = reference.model_dump()
    return validate_scenario(data, "the reference")


def with_recorded_reference(scenario: Scenario, poses: Series) -> Scenario:
    """The scenario with its reference replaced by a recorded one: a ``waypoints``
    reference through the positions of ``poses`` (values (x, y, θ), m, m, rad; θ unused)
    at their times, counted from the first.

    A point equal to the one before it (the reference standing still) is dropped, since a
    spline through the points needs distinct consecutive points: the reference then
    reaches the next point later.

    Raises
    ------
    neurotrack.scenario.ScenarioError
        Fewer than two distinct points, or times that do not increase.
    """
    t = np.asarray(poses.t, dtype=float)
    xy = np.asarray(poses.values, dtype=float)[:, :2]
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])
    data = scenario.model_dump()
    data["reference"] = {
        "kind": "waypoints",
        "points": xy[keep].tolist(),
        "times": (t[keep] - t[0]).tolist(),
    }
    return validate_scenario(data, "the recorded reference")


def drawn_initial_estimate(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The initial estimate a simulated run of ``scenario`` starts from: the true initial
    state plus the error drawn from ``sim.seed`` (``estimator.initial_pose_std``,
    ``initial_twist_std``), as (pose (3,), twist (2,)).  A bag exported from that run
    replays to its estimates only from this start."""
    # The estimator's records and the noise streams do not depend on the plant.
    ideal = scenario.model_copy(
        update={"plant": scenario.plant.model_copy(update={"kind": "ideal"})}
    )
    inputs, _ = kernel_inputs(ideal, draw=False)
    pose0, twist0 = initial_estimate(inputs.est, reference_draws(ideal).initial)
    return np.asarray(pose0, dtype=float), np.asarray(twist0, dtype=float)


def _check(name: str, series: Series, width: int) -> None:
    t, v = np.asarray(series.t, dtype=float), np.asarray(series.values, dtype=float)
    if t.ndim != 1 or v.shape != (t.size, width):
        raise InputError(f"{name}: expected {t.size} readings of {width} values, got {v.shape}")
    if t.size and (not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0)):
        raise InputError(f"{name}: the times must be finite and non-decreasing")


def _steps(t: np.ndarray, dt: float) -> np.ndarray:
    return np.floor(np.asarray(t, dtype=float) / dt + 0.5).astype(np.int64)


def replay(
    scenario: Scenario,
    twist: Series | None,
    pose: Series | None,
    truth_pose: Series,
    truth_twist: Series,
    pose0=None,
    twist0=None,
) -> Result:
    """Run the scenario's estimator and controller over recorded readings.

    Parameters
    ----------
    scenario : Scenario
        The robot, estimator, controller and reference; its duration sets the record's
        length and ``sim.dt`` its steps.
    twist, pose : Series or None
        The readings, (v, ω) in m/s, rad/s and (x, y, θ) in m, m, rad; None for none.
    truth_pose, truth_twist : Series
        The robot's ground truth (x, y, θ) and (v, ω); held between messages.
    pose0, twist0 : array_like, optional
        The filters' initial estimate (default the scenario's: ``estimator.initial_pose``
        and ``initial_twist``, or the true initial state); :func:`drawn_initial_estimate`
        gives a simulated run's.

    Returns
    -------
    Result
        ``scenario.n_steps + 1`` rows of :data:`neurotrack.layout.COLUMNS`.

    Raises
    ------
    InputError
        A series of the wrong shape or with times going back; no ground truth at t = 0; a
        scenario whose twist sensor is the encoders + gyro (a bag's twist readings are
        [v, ω]).
    """
    if scenario.sensors.twist_kind != "twist":
        raise InputError(
            "replay: the readings are [v, ω] twists; the scenario's sensors.twist_kind = "
            f"{scenario.sensors.twist_kind!r} reads encoders and a gyro: set "
            'sensors.twist_kind = "twist"'
        )
    for name, series, width in (
        ("twist readings", twist, 2),
        ("pose readings", pose, 3),
        ("ground-truth pose", truth_pose, 3),
        ("ground-truth twist", truth_twist, 2),
    ):
        if series is not None:
            _check(name, series, width)
    tracker = Tracker(scenario, pose0=pose0, twist0=twist0)
    inputs = tracker.inputs
    dt, n = scenario.sim.dt, scenario.n_steps
    gains, limit = inputs.gains, scenario.robot.torque_limit
    limit = math.inf if limit is None else float(limit)
    truth_k = [_steps(s.t, dt) for s in (truth_pose, truth_twist)]
    if any(k.size == 0 or k[0] > 0 for k in truth_k):
        raise InputError("the ground truth must have a message at or before t = 0")
    at = {
        name: (
            _steps(s.t, dt),
            np.asarray(s.values, dtype=float),
            None if s.stamps is None else _steps(s.stamps, dt),
        )
        for name, s in (("twist", twist), ("pose", pose))
        if s is not None
    }
    stamped = all(a[2] is not None for a in at.values())
    refilter = scenario.estimator.lag_handling == "refilter"
    latest = {name: -1 for name in at}
    cursor = {name: 0 for name in at}
    log = np.full((n + 1, len(COLUMNS)), np.nan)
    col = {c: i for i, c in enumerate(COLUMNS)}
    rejected, repairs = tracker.rejected, tracker.repairs
    for k in range(n + 1):
        t = k * dt
        readings = [math.nan] * 5
        nis = math.nan
        nis_twist = math.nan
        arrived = late = disorder = 0
        stale = tracker.stale
        for name, (steps, values, stamps) in at.items():
            while cursor[name] < steps.size and steps[cursor[name]] <= k:
                j = cursor[name]
                cursor[name] += 1
                if steps[j] < k:
                    continue  # before the record (t < 0): the loop never sees it
                arrived += 1
                # Refiltered, a late reading goes where it was taken; else it is current.
                taken = k if stamps is None else min(int(stamps[j]), k)
                late += taken < k
                disorder += taken < latest[name]
                latest[name] = max(latest[name], taken)
                at_t = taken * dt if refilter else t
                if name == "twist":
                    tracker.feed_twist(at_t, values[j])
                    readings[3:5] = values[j]
                    nis_twist = tracker.nis_twist
                else:
                    tracker.feed_pose(at_t, values[j])
                    readings[0:3] = values[j]
                    nis = tracker.nis
        # The neuron state of step k: the command steps it on to k + 1.
        v_s = tracker.neuron
        cmd = tracker.command(t)
        est = tracker.estimate()
        x, y, th = truth_pose.values[np.searchsorted(truth_k[0], k, side="right") - 1]
        v, w = truth_twist.values[np.searchsorted(truth_k[1], k, side="right") - 1]
        ref = reference_state(inputs.ref, t)
        e_d, e_l, e_th = tracking_error(x, y, th, ref[0], ref[1], ref[2])
        v1 = lyapunov_v1(gains, e_d, e_l, e_th, v_s)
        pose_cov, twist_cov = tracker.pose_cov, tracker.twist_cov
        row = {
            "t": t,
            "x": x,
            "y": y,
            "theta": th,
            "v": v,
            "omega": w,
            "x_ref": ref[0],
            "y_ref": ref[1],
            "theta_ref": ref[2],
            "v_ref": ref[3],
            "omega_ref": ref[4],
            "e_d": e_d,
            "e_l": e_l,
            "e_theta": e_th,
            "v_cmd": cmd.v,
            "omega_cmd": cmd.omega,
            "v_cmd_dot": cmd.v_dot,
            "omega_cmd_dot": cmd.omega_dot,
            "tau_r": cmd.tau_right,
            "tau_l": cmd.tau_left,
            "v_s": v_s,
            "V1": v1,
            "V2": lyapunov_v2(v1, cmd.v, cmd.omega, v, w),
            "x_hat": est.x,
            "y_hat": est.y,
            "theta_hat": est.theta,
            "v_hat": est.v,
            "omega_hat": est.omega,
            "z_x": readings[0],
            "z_y": readings[1],
            "z_theta": readings[2],
            "z_v": readings[3],
            "z_omega": readings[4],
            "P_xx": pose_cov[0, 0],
            "P_yy": pose_cov[1, 1],
            "P_thth": pose_cov[2, 2],
            "P_vv": twist_cov[0, 0],
            "P_ww": twist_cov[1, 1],
            "nees": pose_nees(x, y, th, np.array([est.x, est.y, est.theta]), pose_cov),
            "nis": nis,
            "rejected": tracker.rejected - rejected,
            "repairs": tracker.repairs - repairs,
            "tau_r_cmd": cmd.tau_right,
            "tau_l_cmd": cmd.tau_left,
            "saturated": float(max(abs(cmd.tau_right), abs(cmd.tau_left)) >= limit),
            "cmd_update": float(cmd.update),
            "nees_twist": twist_nees(v, w, np.array([est.v, est.omega]), twist_cov)
            if scenario.estimator.velocity_filter == "kf"
            else math.nan,
            "nis_twist": nis_twist,
            "arrived": arrived,
            # Without stamps a series gives each reading's arrival only.
            "late": late if stamped else math.nan,
            "out_of_order": disorder if stamped else math.nan,
            "too_old": tracker.stale - stale,
        }
        rejected, repairs = tracker.rejected, tracker.repairs
        for name, value in row.items():
            log[k, col[name]] = value
    return Result(scenario=scenario, data=log)
