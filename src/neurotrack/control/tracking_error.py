"""Body-frame tracking error and its dynamics (report eqs. 33, 34)."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, forceinline=False)
def wrap_angle(a):
    """Wrap an angle to [-π, π), rad.

    Angles already in range (the common case between two steps) return at once: a
    branch is cheaper than a float modulo on scalars inside the compiled loop.
    """
    if -math.pi <= a < math.pi:
        return a
    two_pi = 2.0 * math.pi
    a = a - two_pi * math.floor((a + math.pi) / two_pi)
    # Rounding in the line above can land just outside the half-open interval.
    if a >= math.pi:
        a -= two_pi
    elif a < -math.pi:
        a += two_pi
    return a


@njit(cache=True, forceinline=False)
def tracking_error(x, y, theta, x_d, y_d, theta_d):
    """Tracking error in the body frame, report eq. (33) corrected.

    [e_D, e_L, e_θ]ᵀ = T_e [e_x, e_y, e_θ]ᵀ with T_e = [[cos θ, sin θ, 0],
    [-sin θ, cos θ, 0], [0, 0, 1]], e_x = x_d - x, e_y = y_d - y, e_θ = wrap(θ_d - θ).
    (The report writes T_e times the body error on the left side; it is the other way.)

    Parameters
    ----------
    x, y, theta : float
        Robot pose (as seen by the controller), m, m, rad.
    x_d, y_d, theta_d : float
        Reference pose, m, m, rad.

    Returns
    -------
    tuple of float
        (e_D, e_L, e_θ): driving and lateral error in m, heading error in rad in [-π, π).
    """
    ex = x_d - x
    ey = y_d - y
    c, s = math.cos(theta), math.sin(theta)
    return c * ex + s * ey, -s * ex + c * ey, wrap_angle(theta_d - theta)


@njit(cache=True, forceinline=False)
def error_rates(e_d, e_l, e_theta, v, omega, v_d, omega_d):
    """Error dynamics, report eq. (34).

    ė_D = ω e_L - v + v_d cos e_θ,  ė_L = -ω e_D + v_d sin e_θ,  ė_θ = ω_d - ω.

    Parameters
    ----------
    e_d, e_l, e_theta : float
        Body-frame error, m, m, rad.
    v, omega : float
        Robot twist, m/s, rad/s.
    v_d, omega_d : float
        Reference twist, m/s, rad/s.

    Returns
    -------
    tuple of float
        (ė_D, ė_L, ė_θ) in m/s, m/s, rad/s.
    """
    return (
        omega * e_l - v + v_d * math.cos(e_theta),
        -omega * e_d + v_d * math.sin(e_theta),
        omega_d - omega,
    )
