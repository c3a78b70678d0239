"""The estimator and controller of a scenario, stepped from the caller's own loop.

A :class:`Tracker` is the robot's computer of :func:`neurotrack.loop.run_stretch` without
the simulated robot: the twist filter (KF), the pose filter (UKF or EKF per
``estimator.kind``) and the compiled controller (``controller.kind``'s kinematic law at
its rate, its held command between updates, the torque law (55, 56) and the torque
limit).  It calls the same compiled kernels in the same order as the loop, so driving it
with the readings of a simulated run gives that run's estimates and commands bit for bit
(``tests/test_tracker.py``).  The law, the hold and the neuron step are the loop's own step
functions (``_law``, ``_held``, ``_next_state``), and so are the filter steps
(``neurotrack.estimation.timing``: ``predict_filters``, and ``fuse_buffered`` with its gate
and gate reset).

Time is in whole loop steps of ``sim.dt``: the KF's input matrix and process noise are
compiled for one step (``est.kf_b``, ``est.kf_q``), so there is no exact-time predict.
A time t belongs to the nearest step, k = ⌊t / dt + ½⌋; t is seconds since the reference's
start.
The tracker is at a step k_f.  Reaching a later step runs, for every step passed through,
what the loop runs there: the controller at k_f (if not asked yet), then the predict to
k_f + 1 (the KF with the torque commanded at k_f, the pose filter with the KF's posterior
[v̂, ω̂] at k_f).  A reading of step k_f is fused, gated on its NIS as in the loop; a
reading of an earlier step is refused (not fused, counted in :attr:`Tracker.stale`) with
``estimator.lag_handling = "ignore"``; with ``"refilter"`` it is fused where it belongs, as
the loop does (the filters go back to its step and run forward again), unless it is older
than ``estimator.history``.  One reading per sensor and step is kept for such replays (a
second one of the same step replaces the first there).
A reading of step k_f that comes after the command of k_f was asked is still fused: the
next step's command sees it.

With ``sensors.twist_kind = "encoders_gyro"`` the twist readings are the encoders' mean
wheel speeds over their period and the gyro, fed by :meth:`Tracker.feed_wheels`; the
tracker moves the encoders' speeds to the period's end with the torque it commanded over
the step before, as the loop's sensor does, and its twist filter is the KF on
[v, ω, b_g] (``neurotrack.estimation.wheel_kf``).

State: the scenario's records are frozen; the filters' means and covariances, the
controller's held command and the neuron state are arrays held by the tracker and
updated in place (it is a stateful stepper; one per robot, not shared between threads).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from neurotrack.control.protocol import Estimate
from neurotrack.control.torque import torque_law
from neurotrack.control.tracking_error import tracking_error, wrap_angle
from neurotrack.errors import InputError
from neurotrack.estimation.timing import (
    ARRIVING,
    B_STAMP,
    B_STATE,
    B_VALUE,
    fuse_buffered,
    new_buffers,
    predict_filters,
    replay,
    save_prior,
)
from neurotrack.estimation.wheel_kf import encoder_to_end
from neurotrack.loop import _held, _next_state, compiled_law, feature_flags
from neurotrack.lowering import kernel_inputs
from neurotrack.model import saturate_torques
from neurotrack.params import (
    ENCODERS_GYRO,
    LAG_REFILTER,
    PLANT,
    PLANT_MUJOCO,
    UKF,
    VEL_KF,
    is_external,
)
from neurotrack.reference import reference_state
from neurotrack.simulate import revalidate

MAX_ADVANCE = 1_000_000
"""Most loop steps one call may move the tracker on (10⁴ s at dt = 0.01 s): a larger jump is
almost surely a wall-clock or ROS time stamp given where seconds since the start belong."""


class TrackerCommand(NamedTuple):
    """The controller's output at one step.

    Attributes
    ----------
    t : float
        The step's time k·dt, s.
    v, omega : float
        Kinematic command (v_r, ω_r), m/s and rad/s: what a ``/cmd_vel`` robot takes.
    v_dot, omega_dot : float
        Its rates, m/s² and rad/s².
    tau_right, tau_left : float
        Wheel torques of the torque law within ``robot.torque_limit``, N·m (the torque the
        KF takes as its input; the robot's actuator chain is the robot's, not applied here).
    update : bool
        The kinematic law ran at this step (k a multiple of the control period); else the
        last update's command is held per ``controller.hold``.
    """

    t: float
    v: float
    omega: float
    v_dot: float
    omega_dot: float
    tau_right: float
    tau_left: float
    update: bool


@njit(cache=True, forceinline=False)
def _control(inputs, k, pose_hat, twist_hat, tau, law, hold, neuron, out, pursuit, lqr):
    """The loop's controller at step k on the estimate: law or hold, torque law, limit.

    Updates the held command (``hold``), pure pursuit's state and the last update's e_D
    (``law``), the KF's torque input (``tau``) and steps the neuron (``neuron[0]``, as the
    loop does after the plant step).  ``out`` receives (v_r, ω_r, v̇_r, ω̇_r, τ_R, τ_L,
    update 0/1).  ``pursuit``, ``lqr``: as for ``neurotrack.loop.compiled_law``.
    """
    gains, ref, sim, robot = inputs.gains, inputs.ref, inputs.sim, inputs.robot
    schedule = inputs.schedule
    dt = sim.dt
    period = gains.period
    t = k * dt
    update = k % period == 0
    seam = (pose_hat[0], pose_hat[1], pose_hat[2], twist_hat[0], twist_hat[1])
    reference = reference_state(ref, t)
    v_s = neuron[0]
    e_held, pp_tau, pp_vf, pp_wf = law[0], law[1], law[2], law[3]
    error = tracking_error(seam[0], seam[1], seam[2], reference[0], reference[1], reference[2])
    if update:
        cmd, seam, pp_tau, pp_vf, pp_wf = compiled_law(
            ref,
            t,
            k,
            period * dt,
            reference,
            seam,
            error,
            v_s,
            gains,
            sim.mode,
            (schedule.v_axis, schedule.w_axis, schedule.gain, schedule.v_floor),
            (pp_tau, pp_vf, pp_wf),
            pursuit,
            lqr,
        )
        hold[0] = cmd[0]
        hold[1] = cmd[1]
        hold[2] = cmd[2]
        hold[3] = cmd[3]
        hold[4] = t
        e_held = error[0]
    else:
        cmd = _held((hold[0], hold[1], hold[2], hold[3], hold[4]), t, gains.hold)
    tau_r, tau_l = torque_law(
        cmd[0], cmd[1], cmd[2], cmd[3], seam[3], seam[4], robot, gains.c4, gains.c5
    )
    cut_r, cut_l = saturate_torques(tau_r, tau_l, robot.torque_limit)
    tau[0] = cut_r
    tau[1] = cut_l
    law[0] = e_held
    law[1] = pp_tau
    law[2] = pp_vf
    law[3] = pp_wf
    moved = (0.0, 0.0, 0.0, 0.0, 0.0, v_s)
    neuron[0] = _next_state(moved, v_s, e_held, dt, gains, sim.mode)[5]
    for i in range(4):
        out[i] = cmd[i]
    out[4] = cut_r
    out[5] = cut_l
    out[6] = 1.0 if update else 0.0


def _reading(method: str, value, size: int, names: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"Tracker.{method}: the reading must be {size} numbers [{names}], got {value!r}"
        ) from None
    if array.shape != (size,):
        raise InputError(
            f"Tracker.{method}: the reading must have shape ({size},) [{names}], "
            f"got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise InputError(
            f"Tracker.{method}: the reading [{names}] must be finite, got {array.tolist()}"
        )
    return array


def _time(method: str, t) -> float:
    try:
        value = float(t)
    except (TypeError, ValueError):
        raise InputError(f"Tracker.{method}: t must be a number of seconds, got {t!r}") from None
    if not math.isfinite(value):
        raise InputError(f"Tracker.{method}: t must be finite, got {value}")
    return value


class Tracker:
    """A scenario's filters and compiled controller, stepped by the caller.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
        ``sim.mode = "dynamic"``, ``estimator.kind`` "ukf" or "ekf", ``controller.kind`` a
        compiled law (bioinspired, conventional, pure_pursuit, lqr).  Its robot, gains,
        reference, control rate and hold, filters, gates and ``sim.dt`` are used; the plant,
        sensors' noise draws and disturbance are the simulated robot's and are not.
    pose0 : array_like, shape (3,), optional
        Initial pose estimate [x, y, θ] (m, m, rad); default the scenario's
        (``estimator.initial_pose``, else ``initial.pose``), without the random error a
        simulated run adds.
    twist0 : array_like, shape (2,), optional
        Initial twist estimate [v, ω] (m/s, rad/s); default as for ``pose0``.

    Attributes
    ----------
    dt : float
        The loop step ``sim.dt``, s.
    rejected : int
        Readings refused by the NIS gate (``estimator.gate_probability``).
    stale : int
        Readings refused because their step was before ``step``.
    repairs : int
        Covariance repairs of the UKF.
    nis : float
        NIS of the last pose reading fused (NaN before any).

    Raises
    ------
    neurotrack.errors.InputError
        A scenario the tracker cannot run (kinematic mode, the oracle estimator, a Python
        controller, the encoders + gyro twist sensor), or initial estimates of the wrong
        shape or not finite.
    """

    def __init__(self, scenario, pose0=None, twist0=None) -> None:
        scenario = revalidate(scenario, "Tracker")
        if scenario.sim.mode != "dynamic":
            raise InputError(
                'Tracker: sim.mode must be "dynamic" (the kinematic mode has no filters), '
                f"got {scenario.sim.mode!r}"
            )
        if scenario.estimator.kind not in ("ukf", "ekf"):
            raise InputError(
                'Tracker: estimator.kind must be "ukf" or "ekf" (the oracle reads the true '
                f"state, which a robot does not have), got {scenario.estimator.kind!r}"
            )
        if PLANT.code(scenario.plant.kind) == PLANT_MUJOCO:
            # The computer's side does not depend on the plant; lower it as the ideal one.
            scenario = scenario.model_copy(
                update={"plant": scenario.plant.model_copy(update={"kind": "ideal"})}
            )
        inputs, _ = kernel_inputs(scenario, draw=False)
        if is_external(inputs.gains.kind):
            raise InputError(
                "Tracker: controller.kind must be a compiled law (bioinspired, conventional, "
                f"pure_pursuit, lqr), got {scenario.controller.kind!r}"
            )
        est = inputs.est
        self.scenario = scenario
        self._inputs = inputs
        self.dt = inputs.sim.dt
        self._use_kf = est.velocity_filter == VEL_KF
        self._ukf = est.kind == UKF
        self._adaptive_q = bool(est.pose_q_input[0] > 0.0 or est.pose_q_input[1] > 0.0)
        pose = est.pose0 if pose0 is None else _reading("__init__ (pose0)", pose0, 3, "x, y, θ")
        twist = est.twist0 if twist0 is None else _reading("__init__ (twist0)", twist0, 2, "v, ω")
        self._pose_hat = np.array(pose, dtype=float)
        self._pose_hat[2] = wrap_angle(float(self._pose_hat[2]))
        self._pose_cov = est.pose_cov0.copy()
        self._twist_hat = np.array(twist, dtype=float)
        self._twist_cov = est.twist_cov0.copy()
        self._wheels = inputs.wheels.kind == ENCODERS_GYRO
        # The features compiled into the tracker's kernels (neurotrack.loop.feature_flags):
        # the law's (pursuit, LQR) and the filters' (encoders, gate reset, EKF).
        pursuit, lqr, encoders, resets, ekf = feature_flags(inputs)
        self._law_features = (pursuit, lqr)
        self._filter_features = (encoders, resets, ekf)
        if self._wheels:
            # [v̂, ω̂, b̂_g], as the loop's initial state.
            self._twist_hat = np.array([self._twist_hat[0], self._twist_hat[1], 0.0])
            self._twist_cov = np.zeros((3, 3))
            self._twist_cov[:2, :2] = est.twist_cov0
            self._twist_cov[2, 2] = inputs.wheels.filter_bias0_var
        self._q_pose = est.pose_q.copy()
        self._tau = np.zeros(2)
        self._law = np.zeros(4)
        self._hold = np.zeros(5)
        self._neuron = np.zeros(1)
        self._out = np.zeros(7)
        self._work = (
            np.empty(3),
            np.empty((3, 3)),
            np.empty((7, 3)),
            np.empty((7, 3)),
            np.empty((5, 3, 3)),
        )
        self._step = 0
        self._commanded: TrackerCommand | None = None
        self._refilter = est.lag_handling == LAG_REFILTER
        # No reading waits in the tracker: each is fused (or replayed) when it is fed.
        *buffers, self._timing = new_buffers(0, est.history, est.lag_handling, self._twist_hat.size)
        self._buffers = tuple(buffers)
        if self._refilter:
            self._keep_prior()
        self.rejected = 0
        self.stale = 0
        self.repairs = 0
        self.nis = math.nan
        self.nis_twist = math.nan

    @classmethod
    def from_scenario(cls, scenario, pose0=None, twist0=None) -> Tracker:
        """The same as ``Tracker(scenario, pose0, twist0)``."""
        return cls(scenario, pose0, twist0)

    def _step_of(self, method: str, t) -> int:
        return math.floor(_time(method, t) / self.dt + 0.5)

    def _command_now(self) -> TrackerCommand:
        out = self._out
        _control(
            self._inputs,
            self._step,
            self._pose_hat,
            self._twist_hat,
            self._tau,
            self._law,
            self._hold,
            self._neuron,
            out,
            *self._law_features,
        )
        self._commanded = TrackerCommand(
            self._step * self.dt,
            float(out[0]),
            float(out[1]),
            float(out[2]),
            float(out[3]),
            float(out[4]),
            float(out[5]),
            bool(out[6]),
        )
        return self._commanded

    def _advance(self, method: str, k: int) -> None:
        """Run the steps between the tracker's and k as the loop does: command, predict."""
        if k - self._step > MAX_ADVANCE:
            raise InputError(
                f"Tracker.{method}: t = {k * self.dt:.6g} s is {k - self._step} steps after the "
                f"tracker's {self._step * self.dt:.6g} s (at most {MAX_ADVANCE}); t is seconds "
                "since the reference's start, not a wall-clock time"
            )
        encoders, _, ekf = self._filter_features
        while self._step < k:
            if self._commanded is None:
                self._command_now()
            if self._refilter:
                taus = self._buffers[3]
                taus[self._step % taus.shape[0]] = self._tau
            self.repairs += predict_filters(
                self._inputs.est,
                self.dt,
                self._use_kf,
                self._ukf,
                self._adaptive_q,
                self._pose_hat,
                self._pose_cov,
                self._twist_hat,
                self._twist_cov,
                self._q_pose,
                self._tau,
                self._work,
                encoders,
                ekf,
            )
            self._step += 1
            self._commanded = None
            if self._refilter:
                self._keep_prior()

    def _keep_prior(self) -> None:
        prior = self._buffers[2]
        save_prior(
            prior,
            self._step % prior.shape[0],
            self._pose_hat,
            self._pose_cov,
            self._twist_hat,
            self._twist_cov,
        )

    def feed_twist(self, t, reading) -> bool:
        """Fuse a twist reading [v, ω] (m/s, rad/s) taken at time t (s).

        The filters are first predicted to t's step; see the module docstring for the rule.

        Returns
        -------
        bool
            True if fused; False if refused as stale or by the gate.

        Raises
        ------
        neurotrack.errors.InputError
            t not a finite number, or the reading not 2 finite numbers.
        """
        if self._wheels:
            raise InputError(
                'Tracker.feed_twist: sensors.twist_kind = "encoders_gyro"; feed the encoder '
                "and gyro readings with feed_wheels(t, [ω_R, ω_L, g])"
            )
        z = _reading("feed_twist", reading, 2, "v, ω")
        nis, rejected = self._feed("feed_twist", t, z, False)
        self.nis_twist = nis
        return rejected == 0

    def feed_wheels(self, t, reading) -> bool:
        """Fuse an encoders + gyro reading [ω_R, ω_L, g] (rad/s) taken at time t (s).

        ω_R, ω_L are the encoders' mean wheel speeds over the reading period ending at t
        (the difference of the counts over the period), g the gyro's yaw rate.  The tracker
        moves the wheel speeds to t with the torque it commanded over the step before
        (``encoder_to_end``), then fuses as :meth:`feed_twist`; the NIS (3 dof) is kept in
        :attr:`nis_twist`.

        Raises
        ------
        neurotrack.errors.InputError
            The scenario's ``sensors.twist_kind`` is not "encoders_gyro", t not a finite
            number, or the reading not 3 finite numbers.
        """
        if not self._wheels:
            raise InputError(
                'Tracker.feed_wheels: needs sensors.twist_kind = "encoders_gyro" (got '
                f"{self.scenario.sensors.twist_kind!r}); feed [v, ω] with feed_twist"
            )
        z = _reading("feed_wheels", reading, 3, "ω_R, ω_L, g")
        k = self._step_of("feed_wheels", t)
        if k >= self._step:
            self._advance("feed_wheels", k)
            tau = self._tau
        elif self._refilter and k > 0:
            taus = self._buffers[3]
            tau = taus[(k - 1) % taus.shape[0]]
        else:
            tau = np.zeros(2)  # refused as stale below, or the run's first step
        w = self._inputs.wheels
        est = self._inputs.est
        encoder_to_end(z, est.kf_b, tau, self.dt, w.read_time, w.radius, w.half_track, z)
        nis, rejected = self._feed("feed_wheels", t, z, False)
        self.nis_twist = nis
        return rejected == 0

    def feed_pose(self, t, reading) -> bool:
        """Fuse a pose reading [x, y, θ] (m, m, rad) taken at time t (s).

        As :meth:`feed_twist`; the NIS is kept in :attr:`nis`.
        """
        z = _reading("feed_pose", reading, 3, "x, y, θ")
        nis, rejected = self._feed("feed_pose", t, z, True)
        self.nis = nis
        return rejected == 0

    def _feed(self, method: str, t, z: np.ndarray, is_pose: bool) -> tuple[float, int]:
        """A reading taken at t through the loop's own fusion (gate, gate reset, replay).

        Returns (its NIS, 1 if it was not fused: refused as stale, or by the gate).
        """
        k = self._step_of(method, t)
        est = self._inputs.est
        late = k < self._step
        if late and (not self._refilter or self._step - k > est.history):
            self.stale += 1
            return math.nan, 1
        if not late:
            self._advance(method, k)
        buf = self._buffers[1 if is_pose else 0]
        row = buf[k % buf.shape[0]]
        row[B_STAMP] = k
        row[B_STATE] = ARRIVING
        row[B_VALUE : B_VALUE + z.size] = z
        if late:
            nis_twist, nis_pose, rejected, repairs = replay(
                k,
                self._step,
                est,
                self.dt,
                (self._use_kf, self._ukf, self._adaptive_q),
                self._buffers,
                (self._pose_hat, self._pose_cov, self._twist_hat, self._twist_cov),
                self._q_pose,
                est.gate_reset,
                self._timing,
                self._work,
                *self._filter_features,
            )
            nis = nis_pose if is_pose else nis_twist
        else:
            mean, cov = (
                (self._pose_hat, self._pose_cov) if is_pose else (self._twist_hat, self._twist_cov)
            )
            nis, rejected, repairs = fuse_buffered(
                row, is_pose, est, self._use_kf, self._ukf, mean, cov, est.gate_reset,
                self._timing, self._work, *self._filter_features,
            )  # fmt: skip
        self.repairs += int(repairs)
        self.rejected += int(rejected)
        return float(nis), int(rejected)

    def command(self, t) -> TrackerCommand:
        """The command at time t (s): the controller on the current estimate.

        Asked twice in one step, the same command (the controller runs once per step).

        Raises
        ------
        neurotrack.errors.InputError
            t not a finite number, or in a step before the tracker's (time went back).
        """
        k = self._step_of("command", t)
        if k < self._step:
            raise InputError(
                f"Tracker.command: t = {float(t):.6g} s is before the tracker's time "
                f"{self._step * self.dt:.6g} s; commands go forward in time"
            )
        self._advance("command", k)
        if self._commanded is not None:
            return self._commanded
        return self._command_now()

    def estimate(self) -> Estimate:
        """The estimate (x̂, ŷ, θ̂, v̂, ω̂) at the tracker's step, as the controller reads it."""
        p, w = self._pose_hat, self._twist_hat
        return Estimate(float(p[0]), float(p[1]), float(p[2]), float(w[0]), float(w[1]))

    @property
    def pose_cov(self) -> np.ndarray:
        """Pose covariance, 3×3 (m², m·rad, rad²): a copy."""
        return self._pose_cov.copy()

    @property
    def twist_cov(self) -> np.ndarray:
        """Twist covariance, 2×2 ((m/s)², (rad/s)²), 3×3 of [v, ω, b_g] with the encoders +
        gyro sensor: a copy; zero without the KF."""
        return self._twist_cov.copy() if self._use_kf else np.zeros(self._twist_cov.shape)

    @property
    def inputs(self):
        """The kernel records the tracker runs (:class:`neurotrack.loop.LoopInputs`)."""
        return self._inputs

    @property
    def neuron(self) -> float:
        """The bioinspired law's neuron state v_s (51), m/s; 0 for the other laws."""
        return float(self._neuron[0])

    @property
    def step(self) -> int:
        """The loop step k_f the filters are at."""
        return self._step

    @property
    def time(self) -> float:
        """The tracker's time, ``step * dt``, s."""
        return self._step * self.dt
