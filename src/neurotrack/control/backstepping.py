"""Kinematic tracking laws: conventional backstepping (report eqs. 45, 46) and the
bioinspired shunting backstepping law (eqs. 49-51).

Each law gives the velocity command (v_r, ω_r) and, separately, its time derivative
(v̇_r, ω̇_r), computed analytically from the error dynamics (34) and the neuron ODE (51),
never by differencing: the torque law (55, 56) needs them.
"""

from __future__ import annotations

import math

from numba import njit

from neurotrack.params import BIOINSPIRED


@njit(cache=True, forceinline=False)
def angular_command(e_l, e_theta, v_d, omega_d, c2, c3):
    """Angular velocity command, report eqs. (46) = (50).

    ω_r = ω_d + C2 v_d e_L + C3 v_d sin e_θ  (rad/s).
    """
    return omega_d + c2 * v_d * e_l + c3 * v_d * math.sin(e_theta)


@njit(cache=True, forceinline=False)
def angular_command_rate(e_l, e_theta, de_l, de_theta, v_d, v_dot_d, omega_dot_d, c2, c3):
    """Time derivative of (46)/(50).

    ω̇_r = ω̇_d + C2 (v̇_d e_L + v_d ė_L) + C3 (v̇_d sin e_θ + v_d cos e_θ ė_θ)  (rad/s²).
    """
    return (
        omega_dot_d
        + c2 * (v_dot_d * e_l + v_d * de_l)
        + c3 * (v_dot_d * math.sin(e_theta) + v_d * math.cos(e_theta) * de_theta)
    )


@njit(cache=True, forceinline=False)
def shunting_rate(v_s, e_d, a1, b1, d1):
    """Shunting neuron dynamics, report eq. (51).

    v̇_s = -A1 v_s + (B1 - v_s) f(e_D) - (D1 + v_s) g(e_D),
    f(e) = max(e, 0), g(e) = max(-e, 0)  (m/s²).
    """
    f = max(e_d, 0.0)
    g = max(-e_d, 0.0)
    return -a1 * v_s + (b1 - v_s) * f - (d1 + v_s) * g


@njit(cache=True, forceinline=False)
def shunting_step(v_s, e_d, dt, a1, b1, d1):
    """Advance the neuron (51) by dt with e_D held: its exact solution.

    With e_D constant (51) is linear in v_s: a = A1 + |e_D|, v_∞ = (B1 f - D1 g)/a and
    v_s(t + dt) = v_∞ + (v_s - v_∞) e^{-a dt}.  A convex combination of v_s and
    v_∞ ∈ [-D1, B1], so the bound [-D1, B1] holds for any dt.
    """
    f = max(e_d, 0.0)
    g = max(-e_d, 0.0)
    a = a1 + f + g
    v_inf = (b1 * f - d1 * g) / a
    return v_inf + (v_s - v_inf) * math.exp(-a * dt)


@njit(cache=True, forceinline=False)
def conventional_command(e_d, e_theta, v_d, c1):
    """Linear velocity command of conventional backstepping, report eq. (45).

    v_r = C1 e_D + v_d cos e_θ  (m/s).
    """
    return c1 * e_d + v_d * math.cos(e_theta)


@njit(cache=True, forceinline=False)
def bioinspired_command(v_s, e_theta, v_d):
    """Linear velocity command of bioinspired backstepping, report eq. (49).

    v_r = v_s + v_d cos e_θ  (m/s): the bounded neuron state v_s replaces C1 e_D, so the
    command starts from v_d cos e_θ instead of jumping by C1 e_D.
    """
    return v_s + v_d * math.cos(e_theta)


@njit(cache=True, forceinline=False)
def linear_command_rate(drive_rate, e_theta, de_theta, v_d, v_dot_d):
    """Time derivative of (45)/(49): v̇_r = Ḋ + v̇_d cos e_θ - v_d sin e_θ ė_θ.

    Ḋ is C1 ė_D for the conventional law and v̇_s (51) for the bioinspired law (m/s²).
    """
    return drive_rate + v_dot_d * math.cos(e_theta) - v_d * math.sin(e_theta) * de_theta


@njit(cache=True, forceinline=False)
def kinematic_command(gains, e_d, e_l, e_theta, v_s, v_d, omega_d):
    """Velocity command (v_r, ω_r) of the configured law (eqs. 45-46 or 49-50), m/s, rad/s."""
    if gains.kind == BIOINSPIRED:
        v_r = bioinspired_command(v_s, e_theta, v_d)
    else:
        v_r = conventional_command(e_d, e_theta, v_d, gains.c1)
    return v_r, angular_command(e_l, e_theta, v_d, omega_d, gains.c2, gains.c3)


@njit(cache=True, forceinline=False)
def kinematic_command_rate(
    gains, e_d, e_l, e_theta, de_d, de_l, de_theta, v_s, v_d, v_dot_d, omega_dot_d
):
    """Command derivative (v̇_r, ω̇_r) and neuron rate v̇_s of the configured law.

    Parameters
    ----------
    gains : Gains
    e_d, e_l, e_theta : float
        Body-frame error (33), m, m, rad.
    de_d, de_l, de_theta : float
        Its rate (34) at the controller's velocity estimate, m/s, m/s, rad/s.
    v_s : float
        Neuron state, m/s (ignored by the conventional law).
    v_d, v_dot_d, omega_dot_d : float
        Reference speed and rates, m/s, m/s², rad/s².

    Returns
    -------
    tuple of float
        (v̇_r in m/s², ω̇_r in rad/s², v̇_s in m/s²; 0 for the conventional law).
    """
    if gains.kind == BIOINSPIRED:
        vs_dot = shunting_rate(v_s, e_d, gains.a1, gains.b1, gains.d1)
        drive_rate = vs_dot
    else:
        vs_dot = 0.0
        drive_rate = gains.c1 * de_d
    v_dot_r = linear_command_rate(drive_rate, e_theta, de_theta, v_d, v_dot_d)
    w_dot_r = angular_command_rate(
        e_l, e_theta, de_l, de_theta, v_d, v_dot_d, omega_dot_d, gains.c2, gains.c3
    )
    return v_dot_r, w_dot_r, vs_dot


@njit(cache=True, forceinline=False)
def lyapunov_v1(gains, e_d, e_l, e_theta, v_s):
    """Kinematic Lyapunov function, report eq. (52).

    V1 = ½e_D² + ½e_L² + (1/C2)(1 - cos e_θ) + v_s²/(2 B1) for the bioinspired law; the
    conventional law's V1 has no neuron term.  Along the kinematic loop (v = v_r, ω = ω_r)
    V̇1 = -(C3/C2) v_d sin² e_θ - ((A1 + |e_D|)/B1) v_s² (needs B1 = D1), respectively
    -C1 e_D² - (C3/C2) v_d sin² e_θ.
    """
    v1 = 0.5 * e_d * e_d + 0.5 * e_l * e_l + (1.0 - math.cos(e_theta)) / gains.c2
    if gains.kind == BIOINSPIRED:
        v1 += v_s * v_s / (2.0 * gains.b1)
    return v1
