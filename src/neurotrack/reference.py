"""Reference trajectories: t ↦ pose_d, v_d, ω_d and their rates (report eqs. 35, 36 corrected).

Each curve is a planar path p_d(t) = (x_d(t), y_d(t)) whose time derivatives up to the
third order are written out analytically (a waypoint spline: piecewise cubic, exact too).
:func:`flat_outputs` turns them into the robot's reference (differential flatness of the
unicycle):

    θ_d = atan2(ẏ_d, ẋ_d),   v_d = √(ẋ_d² + ẏ_d²)                             (35)
    ω_d = (ÿ_d ẋ_d − ẍ_d ẏ_d) / v_d²                                           (36)
    v̇_d = (ẋ_d ẍ_d + ẏ_d ÿ_d) / v_d
    ω̇_d = [(y⃛_d ẋ_d − x⃛_d ẏ_d) v_d² − 2 (ÿ_d ẋ_d − ẍ_d ẏ_d)(ẋ_d ẍ_d + ẏ_d ÿ_d)] / v_d⁴

Zero-speed rule: where v_d < ``SPEED_EPS`` the reference is at rest: v_d = ω_d = v̇_d = ω̇_d
= 0 and θ_d is the curve's own fallback heading (a line: its heading; a waypoint spline
past its last knot: the final tangent).  (36) is undefined there, and a robot asked to
hold a point has no angular rate to follow.

Shape parameters ``p0 … p7`` of :class:`neurotrack.params.Reference` per kind:

======== ===================================================================
circle   [c_x, c_y, radius, speed, start_angle]: counter-clockwise
figure8  [c_x, c_y, a_x, a_y, Ω]: x = c_x + a_x sin Ωt, y = c_y + a_y sin 2Ωt
line     [x_0, y_0, heading, speed]
sinusoid [x_0, y_0, speed, amplitude, k]: x = x_0 + v t, y = y_0 + A sin(k v t)
sharp    [x_0, y_0, heading, speed, leg, turn_angle, turn_radius]
waypts   [final_heading]; the spline is in ``knots`` and ``coef``
======== ===================================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from neurotrack.params import (
    CIRCLE,
    FIGURE8,
    LINE,
    REFERENCE,
    SHARP_TURN,
    SINUSOID,
    WAYPOINTS,
    Reference,
)

SPEED_EPS = 1e-9
"""Reference speeds below this (m/s) count as standing still."""

_EMPTY_KNOTS = np.zeros(0)
_EMPTY_COEF = np.zeros((4, 0, 2))


@njit(cache=True, forceinline=False)
def _circle(p, t):
    cx, cy, rad, speed, phase0 = p[0], p[1], p[2], p[3], p[4]
    w = speed / rad
    ph = phase0 + w * t
    c, s = math.cos(ph), math.sin(ph)
    return (
        cx + rad * c,
        cy + rad * s,
        -rad * w * s,
        rad * w * c,
        -rad * w * w * c,
        -rad * w * w * s,
        rad * w**3 * s,
        -rad * w**3 * c,
        0.0,
    )


@njit(cache=True, forceinline=False)
def _figure8(p, t):
    cx, cy, ax, ay, w = p[0], p[1], p[2], p[3], p[4]
    c1, s1 = math.cos(w * t), math.sin(w * t)
    c2, s2 = math.cos(2.0 * w * t), math.sin(2.0 * w * t)
    return (
        cx + ax * s1,
        cy + ay * s2,
        ax * w * c1,
        2.0 * ay * w * c2,
        -ax * w * w * s1,
        -4.0 * ay * w * w * s2,
        -ax * w**3 * c1,
        -8.0 * ay * w**3 * c2,
        0.0,
    )


@njit(cache=True, forceinline=False)
def _line(p, t):
    x0, y0, heading, speed = p[0], p[1], p[2], p[3]
    c, s = math.cos(heading), math.sin(heading)
    return x0 + speed * t * c, y0 + speed * t * s, speed * c, speed * s, 0.0, 0.0, 0.0, 0.0, heading


@njit(cache=True, forceinline=False)
def _sinusoid(p, t):
    x0, y0, speed, amp, k = p[0], p[1], p[2], p[3], p[4]
    w = k * speed
    c, s = math.cos(w * t), math.sin(w * t)
    return (
        x0 + speed * t,
        y0 + amp * s,
        speed,
        amp * w * c,
        0.0,
        -amp * w * w * s,
        0.0,
        -amp * w**3 * c,
        0.0,
    )


@njit(cache=True, forceinline=False)
def _sharp_turn(p, t):
    x0, y0, psi0, speed, leg, turn, rad = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    s = speed * t
    c0, s0 = math.cos(psi0), math.sin(psi0)
    if s <= leg:
        return x0 + s * c0, y0 + s * s0, speed * c0, speed * s0, 0.0, 0.0, 0.0, 0.0, psi0
    sign = 1.0 if turn > 0.0 else -1.0
    arc = rad * abs(turn)
    # Centre of the arc: a radius to the left (right for a right turn) of the end of leg 1.
    cx = x0 + leg * c0 - sign * rad * s0
    cy = y0 + leg * s0 + sign * rad * c0
    if s <= leg + arc:
        psi = psi0 + sign * (s - leg) / rad
        cp, sp = math.cos(psi), math.sin(psi)
        rate = sign * speed / rad
        return (
            cx + sign * rad * sp,
            cy - sign * rad * cp,
            speed * cp,
            speed * sp,
            -speed * rate * sp,
            speed * rate * cp,
            -speed * rate * rate * cp,
            -speed * rate * rate * sp,
            psi,
        )
    psi1 = psi0 + turn
    c1, s1 = math.cos(psi1), math.sin(psi1)
    u = s - leg - arc
    return (
        cx + sign * rad * s1 + u * c1,
        cy - sign * rad * c1 + u * s1,
        speed * c1,
        speed * s1,
        0.0,
        0.0,
        0.0,
        0.0,
        psi1,
    )


@njit(cache=True, forceinline=False)
def _cubic(coef, i, d, tau):
    a, b, c, e = coef[0, i, d], coef[1, i, d], coef[2, i, d], coef[3, i, d]
    return (
        ((a * tau + b) * tau + c) * tau + e,
        (3.0 * a * tau + 2.0 * b) * tau + c,
        6.0 * a * tau + 2.0 * b,
        6.0 * a,
    )


@njit(cache=True, forceinline=False)
def _spline(knots, coef, final_heading, t):
    last = knots.shape[0] - 1
    if t > knots[last]:
        # Past the last knot the reference holds the last point at rest.
        tau = knots[last] - knots[last - 1]
        x = _cubic(coef, last - 1, 0, tau)[0]
        y = _cubic(coef, last - 1, 1, tau)[0]
        return x, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, final_heading
    i = min(max(np.searchsorted(knots, t, side="right") - 1, 0), last - 1)
    tau = t - knots[i]
    x, xd, xdd, xddd = _cubic(coef, i, 0, tau)
    y, yd, ydd, yddd = _cubic(coef, i, 1, tau)
    return x, y, xd, yd, xdd, ydd, xddd, yddd, final_heading


@njit(cache=True, forceinline=False)
def path_derivatives(ref, t):
    """Position of the reference curve and its first three time derivatives.

    Parameters
    ----------
    ref : Reference
    t : float
        Time, s (t ≥ 0).

    Returns
    -------
    tuple of 9 float
        (x, y, ẋ, ẏ, ẍ, ÿ, x⃛, y⃛, fallback_heading) in m, m/s, m/s², m/s³ and rad.
    """
    p = (ref.p0, ref.p1, ref.p2, ref.p3, ref.p4, ref.p5, ref.p6, ref.p7)
    if ref.kind == CIRCLE:
        return _circle(p, t)
    if ref.kind == FIGURE8:
        return _figure8(p, t)
    if ref.kind == LINE:
        return _line(p, t)
    if ref.kind == SINUSOID:
        return _sinusoid(p, t)
    if ref.kind == SHARP_TURN:
        return _sharp_turn(p, t)
    return _spline(ref.knots, ref.coef, ref.p0, t)


@njit(cache=True, forceinline=False)
def flat_outputs(x, y, xd, yd, xdd, ydd, xddd, yddd, fallback_heading):
    """Robot reference from the path derivatives, report eqs. (35), (36) corrected.

    v_d = √(ẋ² + ẏ²) (the report prints √(x² + y²)); ω_d = (ÿẋ − ẍẏ)/v_d²; θ_d the
    tangent direction; v̇_d and ω̇_d their exact time derivatives.  Below ``SPEED_EPS``
    the zero-speed rule of the module docstring applies.

    Returns
    -------
    tuple of 7 float
        (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d) in m, m, rad, m/s, rad/s, m/s², rad/s².
    """
    speed2 = xd * xd + yd * yd
    if speed2 < SPEED_EPS * SPEED_EPS:
        return x, y, fallback_heading, 0.0, 0.0, 0.0, 0.0
    speed = math.sqrt(speed2)
    cross = ydd * xd - xdd * yd
    dot = xd * xdd + yd * ydd
    omega = cross / speed2
    v_dot = dot / speed
    omega_dot = ((yddd * xd - xddd * yd) * speed2 - 2.0 * cross * dot) / (speed2 * speed2)
    return x, y, math.atan2(yd, xd), speed, omega, v_dot, omega_dot


@njit(cache=True, forceinline=False)
def reference_state(ref, t):
    """The reference at time t: pose_d, v_d, ω_d, v̇_d, ω̇_d (report eqs. 35, 36).

    Parameters
    ----------
    ref : Reference
    t : float
        Time, s.

    Returns
    -------
    tuple of 7 float
        (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d) in m, m, rad, m/s, rad/s, m/s², rad/s².
    """
    x, y, xd, yd, xdd, ydd, xddd, yddd, fb = path_derivatives(ref, t)
    return flat_outputs(x, y, xd, yd, xdd, ydd, xddd, yddd, fb)


@njit(cache=True, forceinline=False)
def reference_table(ref, dt, n_steps):
    """:func:`reference_state` (report eqs. 35, 36) at every step t_k = k·dt of a run,
    k = 0 … n_steps.

    The reference is the same for every robot of a batch, so a batch computes it once, here,
    and its robots' loops read it from the table (``neurotrack.loop.LoopInputs``).

    Parameters
    ----------
    ref : Reference
    dt : float
        Step, s.
    n_steps : int

    Returns
    -------
    ndarray, shape (n_steps + 1, 7)
        Row k is (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d) at t = k·dt, in m, m, rad, m/s,
        rad/s, m/s², rad/s².
    """
    table = np.empty((n_steps + 1, 7))
    for k in range(n_steps + 1):
        row = reference_state(ref, k * dt)
        for i in range(7):
            table[k, i] = row[i]
    return table


def sample_reference(ref: Reference, times: np.ndarray) -> np.ndarray:
    """Evaluate :func:`reference_state` at many times.

    Parameters
    ----------
    ref : Reference
    times : ndarray, shape (T,)
        Times, s.

    Returns
    -------
    ndarray, shape (T, 7)
        Rows (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d).
    """
    return np.array([reference_state(ref, float(t)) for t in np.asarray(times, dtype=float)])


def _pad(values) -> tuple:
    return tuple(float(v) for v in values) + (0.0,) * (8 - len(values))


def _waypoint_spline(points, speed: float, times=None) -> Reference:
    pts = np.asarray(points, dtype=float)
    chords = np.diff(pts, axis=0)
    lengths = np.hypot(chords[:, 0], chords[:, 1])
    if times is None:
        knots = np.concatenate([[0.0], np.cumsum(lengths) / speed])
        start_vel = speed * chords[0] / lengths[0]
        end_vel = speed * chords[-1] / lengths[-1]
    else:
        # A recorded reference: each point at its time, the ends at their chords' speeds.
        knots = np.asarray(times, dtype=float)
        start_vel = chords[0] / (knots[1] - knots[0])
        end_vel = chords[-1] / (knots[-1] - knots[-2])
    spline = CubicSpline(knots, pts, bc_type=((1, start_vel), (1, end_vel)))
    final_heading = math.atan2(end_vel[1], end_vel[0])
    return Reference(WAYPOINTS, *_pad([final_heading]), knots, np.ascontiguousarray(spline.c))


def reference_from_config(cfg) -> Reference:
    """Build the compiled reference record from a scenario's ``[reference]`` section.

    Parameters
    ----------
    cfg : object
        A validated reference configuration (``neurotrack.scenario``) with a ``kind``
        attribute and that kind's shape fields.

    Returns
    -------
    Reference
    """
    kind = cfg.kind
    if kind == "circle":
        p = [cfg.center[0], cfg.center[1], cfg.radius, cfg.speed, cfg.start_angle]
    elif kind == "figure8":
        p = [
            cfg.center[0],
            cfg.center[1],
            cfg.amplitude_x,
            cfg.amplitude_y,
            2.0 * math.pi / cfg.period,
        ]
    elif kind == "line":
        p = [cfg.start[0], cfg.start[1], cfg.heading, cfg.speed]
    elif kind == "sinusoid":
        p = [cfg.start[0], cfg.start[1], cfg.speed, cfg.amplitude, 2.0 * math.pi / cfg.wavelength]
    elif kind == "sharp_turn":
        p = [
            cfg.start[0],
            cfg.start[1],
            cfg.heading,
            cfg.speed,
            cfg.leg_length,
            cfg.turn_angle,
            cfg.turn_radius,
        ]
    elif kind == "waypoints":
        return _waypoint_spline(cfg.points, cfg.speed, cfg.times)
    else:
        REFERENCE.code(kind)  # raises, naming the allowed kinds
    return Reference(REFERENCE.code(kind), *_pad(p), _EMPTY_KNOTS, _EMPTY_COEF)
