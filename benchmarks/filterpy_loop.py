"""The report's closed loop built on FilterPy 2.0's filters: the baseline we compare with.

``filterpy.kalman.KalmanFilter`` on [v, ω] and ``UnscentedKalmanFilter``
(``MerweScaledSigmaPoints``, with the angle hooks below) on the pose, in a Python loop that
calls neurotrack's controller and plant kernels once per step and feeds both filters the
readings neurotrack's loop gets.  Used by ``bench_estimation.py`` (speed) and by
``tests/test_filterpy_loop.py`` (the two loops must agree).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from neurotrack.control.backstepping import (
    kinematic_command,
    kinematic_command_rate,
    shunting_step,
)
from neurotrack.control.torque import torque_law
from neurotrack.control.tracking_error import error_rates, tracking_error, wrap_angle
from neurotrack.estimation.pose_model import input_noise_cov, motion_input, pose_motion
from neurotrack.loop import initial_estimate, integrate_step
from neurotrack.lowering import kernel_inputs, reference_draws
from neurotrack.model import saturate_torques
from neurotrack.params import MOTION_EULER
from neurotrack.reference import reference_state
from neurotrack.sensors import sensor_reading


def circular_mean(sigmas, wm):
    """FilterPy ``x_mean_fn``: weighted mean with a circular mean for θ."""
    return np.array(
        [
            wm @ sigmas[:, 0],
            wm @ sigmas[:, 1],
            math.atan2(wm @ np.sin(sigmas[:, 2]), wm @ np.cos(sigmas[:, 2])),
        ]
    )


def residual(a, b):
    """FilterPy ``residual_x``: difference with θ wrapped to [-π, π)."""
    d = np.asarray(a, dtype=float) - b
    d[2] = wrap_angle(d[2])
    return d


def state_add(x, dx):
    """FilterPy ``state_add``: sum with θ wrapped to [-π, π)."""
    s = x + dx
    s[2] = wrap_angle(s[2])
    return s


def pose_ukf(alpha, beta, kappa, dt, model=MOTION_EULER):
    """A FilterPy UKF on the pose with the models (43) (or ``model``'s arc), (44) and the
    angle hooks."""
    points = MerweScaledSigmaPoints(3, alpha=alpha, beta=beta, kappa=kappa)
    return UnscentedKalmanFilter(
        dim_x=3,
        dim_z=3,
        dt=dt,
        hx=lambda s: np.asarray(s, float),
        fx=lambda s, dt, u: np.array(pose_motion(s[0], s[1], s[2], u[0], u[1], dt, model)),
        points=points,
        x_mean_fn=circular_mean,
        z_mean_fn=circular_mean,
        residual_x=residual,
        residual_z=residual,
        state_add=state_add,
    )


def filterpy_loop(scenario):
    """Run a scenario's loop with FilterPy's filters.

    Covers what the report preset uses: the bioinspired law, KF + UKF, no gating, no
    latency.

    Returns
    -------
    tuple of ndarray
        True poses and the UKF's estimates, shapes (T, 3).
    """
    inputs, draws = kernel_inputs(scenario, draw=False)[0], reference_draws(scenario)
    robot, gains, ref, dist, sim, est, tw, po, accel, z0 = inputs[:10]
    dt = sim.dt
    kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=2)
    kf.F, kf.H, kf.B, kf.Q, kf.R = np.eye(2), np.eye(2), est.kf_b, est.kf_q, est.kf_r
    pose0, twist0 = initial_estimate(est, draws.initial)
    kf.x, kf.P = twist0, est.twist_cov0.copy()
    es = scenario.estimator
    ukf = pose_ukf(es.alpha, es.beta, es.kappa, dt, est.motion_model)
    ukf.x, ukf.P, ukf.R = pose0, est.pose_cov0.copy(), est.pose_r
    # FilterPy's update uses the points drawn by the last predict; before the first
    # predict there are none, so draw them from the initial estimate.
    ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)
    q_pose = np.empty((3, 3))
    hist = np.empty((1, 5))
    z_v, z_p = np.empty(2), np.empty(3)
    z = z0
    tau = np.zeros(2)
    poses = np.empty((sim.n_steps + 1, 3))
    estimates = np.empty((sim.n_steps + 1, 3))
    for k in range(sim.n_steps + 1):
        t = k * dt
        hist[0] = z[:5]
        poses[k] = z[:3]
        if k > 0:
            v_in, w_in = kf.x[0], kf.x[1]
            kf.predict(u=tau)
            v_in, w_in = motion_input(est.motion_model, v_in, w_in, kf.x)
            input_noise_cov(
                ukf.x[2], v_in, w_in, dt, est.motion_model, est.pose_q_input, est.pose_q, q_pose
            )
            ukf.Q = q_pose
            ukf.predict(u=(v_in, w_in))
        if k % tw.period == 0 and sensor_reading(
            hist, 0, 3, tw, draws.twist, draws.twist_faults, k, z_v
        ):
            kf.update(z_v.copy())
        if k % po.period == 0 and sensor_reading(
            hist, 0, 0, po, draws.pose, draws.pose_faults, k, z_p
        ):
            ukf.update(z_p.copy())
        estimates[k] = ukf.x
        x_d, y_d, th_d, v_d, w_d, vd_dot, wd_dot = reference_state(ref, t)
        e_d, e_l, e_th = tracking_error(ukf.x[0], ukf.x[1], ukf.x[2], x_d, y_d, th_d)
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, z[5], v_d, w_d)
        de = error_rates(e_d, e_l, e_th, kf.x[0], kf.x[1], v_d, w_d)
        vr_dot, wr_dot, _ = kinematic_command_rate(
            gains, e_d, e_l, e_th, *de, z[5], v_d, vd_dot, wd_dot
        )
        tau[:] = saturate_torques(
            *torque_law(v_r, w_r, vr_dot, wr_dot, kf.x[0], kf.x[1], robot, gains.c4, gains.c5),
            robot.torque_limit,
        )
        if k == sim.n_steps:
            break
        a_v, a_w = accel * draws.process[k]
        z = integrate_step(
            sim.integrator, t, z, dt, tau[0], tau[1], a_v, a_w, robot, gains, ref, dist, sim.mode
        )
        v_s = shunting_step(z[5], e_d, dt, gains.a1, gains.b1, gains.d1)
        z = (z[0], z[1], wrap_angle(z[2]), z[3], z[4], v_s)
    return poses, estimates
