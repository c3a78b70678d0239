"""LQR on the linearised tracking-error dynamics (report eqs. 33, 34): gains, schedule, law.

The error e = [e_D, e_L, e_θ] of (33) obeys (34). With the feed-forward inputs
u = [v - v_d cos e_θ, ω - ω_d] and (34) linearised at e = 0, u = 0:

    ė = A(v_d, ω_d) e + B u,   A = [[0, ω_d, 0], [-ω_d, 0, v_d], [0, 0, 0]],
                                B = [[-1, 0], [0, 0], [0, -1]].

The pair (A, B) is controllable iff (v_d, ω_d) ≠ (0, 0). The gain K = R⁻¹BᵀX comes from the
continuous algebraic Riccati equation (set-up, Python, scipy); in the loop the gain is read
from a schedule over (v_d, ω_d) by bilinear interpolation (compiled) and applied as
u = -K s with s = [e_D, e_L, sin e_θ].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numba import njit


class GainSchedule(NamedTuple):
    """LQR gains on a uniform (v_d, ω_d) grid, read by :func:`scheduled_gain`.

    Attributes
    ----------
    v_axis : ndarray, shape (n_v,)
        Uniform, increasing reference speeds of the nodes, m/s (all ≥ ``v_floor``).
    w_axis : ndarray, shape (n_w,)
        Uniform, increasing reference turn rates of the nodes, rad/s.
    gain : ndarray, shape (n_v, n_w, 2, 3)
        ``gain[i, j]`` is K at (v_axis[i], w_axis[j]); rows (u₁ in m/s, u₂ in rad/s), columns
        (e_D in m, e_L in m, sin e_θ).
    v_floor : float
        Smallest speed the gain is evaluated at, m/s: near v_d = ω_d = 0 the pair (A, B)
        loses controllability and X grows without bound.
    """

    v_axis: np.ndarray
    w_axis: np.ndarray
    gain: np.ndarray
    v_floor: float


def error_matrices(v_d: float, omega_d: float) -> tuple[np.ndarray, np.ndarray]:
    """Linearisation of the error dynamics (34) at e = 0, u = 0.

    Parameters
    ----------
    v_d, omega_d : float
        Reference twist, m/s, rad/s.

    Returns
    -------
    A : ndarray, shape (3, 3)
        ∂ė/∂e for e = [e_D, e_L, e_θ] (m, m, rad), 1/s and m/(s rad).
    B : ndarray, shape (3, 2)
        ∂ė/∂u for u = [v - v_d cos e_θ, ω - ω_d] (m/s, rad/s); dimensionless.
    """
    a = np.array([[0.0, omega_d, 0.0], [-omega_d, 0.0, v_d], [0.0, 0.0, 0.0]])
    b = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, -1.0]])
    return a, b


def _weight(w: np.ndarray | list[float], n: int) -> np.ndarray:
    """A weight as an (n, n) matrix: a length-n diagonal or the matrix itself."""
    m = np.asarray(w, dtype=float)
    m = np.diag(m) if m.ndim == 1 else m
    if m.shape != (n, n):
        raise ValueError(f"weight must be a length-{n} diagonal or an ({n}, {n}) matrix")
    return m


def lqr_gain(
    v_d: float, omega_d: float, q: np.ndarray | list[float], r: np.ndarray | list[float]
) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain of the linearised error dynamics at one reference twist.

    Minimises ∫ (eᵀQe + uᵀRu) dt for ė = A e + B u (:func:`error_matrices`).

    Parameters
    ----------
    v_d, omega_d : float
        Reference twist, m/s, rad/s; not both zero (the pair is then uncontrollable).
    q : array_like, shape (3,) or (3, 3)
        State weight Q (diagonal or full), on (e_D m, e_L m, e_θ rad): 1/m², 1/rad².
    r : array_like, shape (2,) or (2, 2)
        Input weight R (diagonal or full), on (u₁ m/s, u₂ rad/s): s²/m², s²/rad².

    Returns
    -------
    K : ndarray, shape (2, 3)
        R⁻¹BᵀX; the law is u = -K e.
    X : ndarray, shape (3, 3)
        Stabilising solution of the CARE AᵀX + XA - XBR⁻¹BᵀX + Q = 0 (cost-to-go eᵀXe).
    """
    a, b = error_matrices(v_d, omega_d)
    qm, rm = _weight(q, 3), _weight(r, 2)
    x = scipy.linalg.solve_continuous_are(a, b, qm, rm)
    return np.linalg.solve(rm, b.T @ x), x


def _axis(lo: float, hi: float, n: int) -> np.ndarray:
    """Uniform axis over [lo, hi] with n nodes; one node if the interval has zero width."""
    if hi < lo:
        raise ValueError(f"empty range [{lo}, {hi}]")
    return np.array([lo]) if hi == lo else np.linspace(lo, hi, n)


def gain_schedule(
    v_range: tuple[float, float],
    w_range: tuple[float, float],
    q: np.ndarray | list[float],
    r: np.ndarray | list[float],
    n_v: int = 9,
    n_w: int = 17,
    v_floor: float = 0.05,
) -> GainSchedule:
    """LQR gains on a uniform grid over the reference's speeds and turn rates.

    Parameters
    ----------
    v_range : (float, float)
        Range (low, high) of v_d, m/s; both ends are raised to ``v_floor`` first.
    w_range : (float, float)
        Range (low, high) of ω_d, rad/s.
    q, r : array_like
        Weights, as in :func:`lqr_gain`.
    n_v, n_w : int
        Nodes per axis (≥ 2); an axis of zero width gets a single node.
    v_floor : float
        Smallest speed the gain is evaluated at, m/s (> 0).

    Returns
    -------
    GainSchedule
        The grid and its gains, shape (n_v, n_w, 2, 3).
    """
    if v_floor <= 0.0 or n_v < 2 or n_w < 2:
        raise ValueError("need v_floor > 0 and at least two nodes per axis")
    v_axis = _axis(max(v_range[0], v_floor), max(v_range[1], v_floor), n_v)
    w_axis = _axis(w_range[0], w_range[1], n_w)
    gain = np.empty((v_axis.size, w_axis.size, 2, 3))
    for i, v in enumerate(v_axis):
        for j, w in enumerate(w_axis):
            gain[i, j] = lqr_gain(v, w, q, r)[0]
    return GainSchedule(v_axis, w_axis, gain, float(v_floor))


@njit(cache=True, forceinline=False)
def _cell(axis, x):
    """Clamped cell of a uniform axis: (lower node, upper node, weight of the upper in [0, 1])."""
    n = axis.size
    if n == 1 or x <= axis[0]:
        return 0, min(1, n - 1), 0.0
    if x >= axis[n - 1]:
        return n - 2, n - 1, 1.0
    i = min(int((x - axis[0]) / (axis[1] - axis[0])), n - 2)
    return i, i + 1, (x - axis[i]) / (axis[i + 1] - axis[i])


@njit(cache=True, forceinline=False)
def scheduled_gain(schedule, v_d, omega_d):
    """Gain at a reference twist: clamped bilinear interpolation of a :class:`GainSchedule`.

    The same interpolation (:func:`_entry`) as the loop's :func:`lqr_law`.

    Parameters
    ----------
    schedule : GainSchedule
        Grid of gains from :func:`gain_schedule`.
    v_d, omega_d : float
        Reference twist, m/s, rad/s; the speed is read as max(v_d, v_floor), and both are
        clamped to the axes.

    Returns
    -------
    ndarray, shape (2, 3)
        Interpolated K (exact at the nodes).
    """
    i0, i1, tv, sv = _cell_slope(schedule.v_axis, max(v_d, schedule.v_floor))
    j0, j1, tw, sw = _cell_slope(schedule.w_axis, omega_d)
    cell = (i0, i1, j0, j1, tv, tw, sv, sw, 0.0, 0.0)
    k = np.empty((2, 3))
    for row in range(2):
        for col in range(3):
            k[row, col] = _entry(schedule.gain, row, col, cell)[0]
    return k


@njit(cache=True, forceinline=False)
def _cell_slope(axis, x):
    """Cell of :func:`_cell` and d(weight)/dx: 1/h inside the axis, 0 where x is clamped."""
    i0, i1, w = _cell(axis, x)
    n = axis.size
    if n == 1 or x <= axis[0] or x >= axis[n - 1]:
        return i0, i1, w, 0.0
    return i0, i1, w, 1.0 / (axis[i1] - axis[i0])


@njit(cache=True, forceinline=False)
def _entry(gain, row, col, cell):
    """One entry of the interpolated K and of K̇ (see :func:`lqr_law`)."""
    i0, i1, j0, j1, tv, tw, sv, sw, vd_dot, wd_dot = cell
    g00 = gain[i0, j0, row, col]
    g01 = gain[i0, j1, row, col]
    g10 = gain[i1, j0, row, col]
    g11 = gain[i1, j1, row, col]
    lo = (1.0 - tw) * g00 + tw * g01
    hi = (1.0 - tw) * g10 + tw * g11
    dk_dw = ((1.0 - tv) * (g01 - g00) + tv * (g11 - g10)) * sw
    return (1.0 - tv) * lo + tv * hi, (hi - lo) * sv * vd_dot + dk_dw * wd_dot


@njit(cache=True, forceinline=False)
def _row(gain, row, cell, s):
    """K_row·s and d(K_row·s)/dt for s = (s, ṡ) = (e_D, e_L, sin e_θ, ė_D, ė_L, cos e_θ ė_θ)."""
    k0, kd0 = _entry(gain, row, 0, cell)
    k1, kd1 = _entry(gain, row, 1, cell)
    k2, kd2 = _entry(gain, row, 2, cell)
    u = k0 * s[0] + k1 * s[1] + k2 * s[2]
    return u, kd0 * s[0] + kd1 * s[1] + kd2 * s[2] + k0 * s[3] + k1 * s[4] + k2 * s[5]


@njit(cache=True, forceinline=False)
def lqr_law(
    v_axis, w_axis, gain, v_floor, e_d, e_l, e_theta, de_d, de_l, de_theta, v_d, w_d, vd_dot, wd_dot
):
    """Scheduled LQR command and its analytic rate (report eqs. 33, 34 linearised).

    v_r = v_d cos e_θ − K₁(v_d, ω_d)·s,  ω_r = ω_d − K₂(v_d, ω_d)·s,  s = [e_D, e_L, sin e_θ];
    v̇_r = v̇_d cos e_θ − v_d sin e_θ ė_θ − K̇₁·s − K₁·ṡ,  ω̇_r = ω̇_d − K̇₂·s − K₂·ṡ, with
    ṡ = [ė_D, ė_L, cos e_θ ė_θ] and K̇ = ∂K/∂v_d v̇_d + ∂K/∂ω_d ω̇_d, the partials of the
    bilinear interpolant (constant in a cell, 0 on a clamped axis or below ``v_floor``).

    Parameters
    ----------
    v_axis, w_axis, gain, v_floor
        The fields of a :class:`GainSchedule` (arrays passed apart, as the loop holds them).
    e_d, e_l, e_theta : float
        Tracking error (33), m, m, rad.
    de_d, de_l, de_theta : float
        Its rate (34) at the estimated twist, m/s, m/s, rad/s.
    v_d, w_d, vd_dot, wd_dot : float
        Reference twist and its rate, m/s, rad/s, m/s², rad/s².

    Returns
    -------
    tuple of 4 float
        (v_r, ω_r, v̇_r, ω̇_r) in m/s, rad/s, m/s², rad/s².
    """
    i0, i1, tv, sv = _cell_slope(v_axis, max(v_d, v_floor))
    j0, j1, tw, sw = _cell_slope(w_axis, w_d)
    sn, cs = math.sin(e_theta), math.cos(e_theta)
    cell = (i0, i1, j0, j1, tv, tw, sv, sw, vd_dot, wd_dot)
    s = (e_d, e_l, sn, de_d, de_l, cs * de_theta)
    u0, du0 = _row(gain, 0, cell, s)
    u1, du1 = _row(gain, 1, cell, s)
    v_r = v_d * cs - u0
    w_r = w_d - u1
    vr_dot = vd_dot * cs - v_d * sn * de_theta - du0
    wr_dot = wd_dot - du1
    return v_r, w_r, vr_dot, wr_dot
