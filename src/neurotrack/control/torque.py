"""Torque tracking law, report eqs. (54)-(56) corrected, and the Lyapunov function V2 (59)."""

from __future__ import annotations

from numba import njit


@njit(cache=True, forceinline=False)
def torque_law(v_r, omega_r, v_dot_r, omega_dot_r, v, omega, robot, c4, c5):
    """Wheel torques that make the velocity error decay, report eqs. (55), (56) corrected.

    With e_v = v_r - v and e_ω = ω_r - ω (54):

        τ_R = (m r/2)(v̇_r + C4 e_v) + (I r/(2l))(ω̇_r + C5 e_ω)
        τ_L = (m r/2)(v̇_r + C4 e_v) - (I r/(2l))(ω̇_r + C5 e_ω)

    The report's c is l, and its (57), (58) print I r/(2l) = 0.05 (it is 0.25 for its
    values) and the bracket (v̇_r + 5v) (it is v̇_r + C4 e_v).  On the corrected model
    (31) this gives v̇ = v̇_r + C4 e_v, ω̇ = ω̇_r + C5 e_ω, i.e. ė_v = -C4 e_v and
    ė_ω = -C5 e_ω exactly when nothing saturates.

    Parameters
    ----------
    v_r, omega_r : float
        Velocity command, m/s, rad/s.
    v_dot_r, omega_dot_r : float
        Its time derivative, m/s², rad/s².
    v, omega : float
        The controller's estimate of the robot twist, m/s, rad/s.
    robot : Robot
    c4, c5 : float
        Velocity-error gains, 1/s.

    Returns
    -------
    tuple of float
        (τ_R, τ_L) in N·m, before saturation.
    """
    linear = 0.5 * robot.mass * robot.wheel_radius * (v_dot_r + c4 * (v_r - v))
    angular = (
        robot.inertia
        * robot.wheel_radius
        / (2.0 * robot.half_track)
        * (omega_dot_r + c5 * (omega_r - omega))
    )
    return linear + angular, linear - angular


@njit(cache=True, forceinline=False)
def lyapunov_v2(v1, v_r, omega_r, v, omega):
    """Lyapunov function of the torque loop, report eq. (59): V2 = V1 + ½e_v² + ½e_ω²."""
    ev = v_r - v
    ew = omega_r - omega
    return v1 + 0.5 * ev * ev + 0.5 * ew * ew
