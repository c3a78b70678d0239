"""Regulated pure pursuit on a time-parameterised reference (Nav2 RPP, Macenski et al. 2023).

The reference p_d(t) of (35, 36) is a curve parameterised by time. Pure pursuit steers along
the arc through the robot, tangent to its heading, that ends at a look-ahead point on the curve;
its speed is regulated by the arc's curvature as in Nav2's Regulated Pure Pursuit, plus a
time-keeping term that makes the robot catch up with p_d(t). The steps, each one kernel:

1. :func:`projection` — where the robot is along the curve: τ_p, the reference time of the
   nearest point (warm-started Newton on φ(τ) = ½|p_d(τ) − p|², monotone in time);
2. :func:`lookahead` — the target: τ_L > τ_p with |p_d(τ_L) − p| = √(L_d² + d²),
   d = |p_d(τ_p) − p|;
3. :func:`pursuit_arc` — curvature κ = 2 y_L/(x_L² + y_L²) of the arc (target in the robot
   frame, the rotation T_e of (33)), speed v_d(τ_p) + k_s e_s regulated by κ, ω = κ v;
4. :func:`command_filter` — a first-order filter whose output is the command and whose rate is
   the command's rate (no analytic derivative exists through the root finding and the clamps).

:func:`pursuit_command` chains them; the caller keeps the state (τ_p, v_f, ω_f) between
control updates. Units: m, rad, s throughout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.control.tracking_error import tracking_error
from neurotrack.params import WAYPOINTS
from neurotrack.reference import path_derivatives

PROJECTION_STEPS = 3
"""Most Newton steps of the projection per call (it stops once a step is below ``NEWTON_TOL``).

Warm-started a control period behind (≤ 0.05 s of reference time), two steps leave ≈ 1e-7 s on
the figure eight's tight ends; the third, when needed, brings it to rounding."""

NEWTON_TOL = 1e-10
"""Newton step (s) below which the projection and the look-ahead root have converged."""

MAX_STEP = 0.5
"""Largest Newton step of the projection, s: keeps a step on the branch it started on."""

MIN_CURVATURE_OF_PHI = 1e-9
"""φ'' (m²/s²) at or below which the projection keeps its time (reference at rest)."""

SCAN_HORIZON = 5.0
"""The first projection scans reference times [0, SCAN_HORIZON] s ..."""

SCAN_STEP = 0.05
"""... every SCAN_STEP s, then refines the best one by Newton."""

LOOKAHEAD_STEPS = 8
"""Most Newton steps of the look-ahead root (it stops once a step is below ``NEWTON_TOL``)."""

V_FLOOR = 0.05
"""Smallest speed the look-ahead's time guess and window are computed with, m/s."""

LOOKAHEAD_WINDOW = 3.0
"""The look-ahead time stays in [τ_p, τ_p + LOOKAHEAD_WINDOW · L_d / max(v_d, V_FLOOR)]."""

MIN_CHORD2 = 1e-3
"""Squared distance to the target (m²) below which the curvature is 0 (Nav2's threshold)."""

STOP_RADIUS = 0.02
"""After a reference's end, the robot stops within this distance of its last point, m."""


@njit(cache=True, forceinline=False)
def reference_end(ref):
    """Time at which the reference stops, s: a waypoint spline's last knot, else ``inf``.

    Parameters
    ----------
    ref : Reference

    Returns
    -------
    float
        t_N in s; past it the reference holds the last point at rest.
    """
    if ref.kind == WAYPOINTS:
        return ref.knots[ref.knots.shape[0] - 1]
    return np.inf


@njit(cache=True, forceinline=False)
def path_speed(ref, tau):
    """Reference speed v_d(τ) = |ṗ_d(τ)| of (35), m/s (0 past a waypoint spline's end)."""
    xd, yd = path_derivatives(ref, tau)[2:4]
    return math.sqrt(xd * xd + yd * yd)


@njit(cache=True, forceinline=False)
def _phi_derivatives(ref, tau, x, y):
    """φ'(τ), φ''(τ) of φ = ½|p_d(τ) − p|² (design §2.1): m²/s, m²/s²."""
    # The path's own derivatives: ṗ_d = v_d u(θ_d) and p̈_d = v̇_d u(θ_d) + v_d ω_d u⊥(θ_d)
    # of (35, 36), without the atan2 and square root the flat outputs would cost.
    x_d, y_d, xd, yd, xdd, ydd, _, _, _ = path_derivatives(ref, tau)
    dx, dy = x_d - x, y_d - y
    return dx * xd + dy * yd, xd * xd + yd * yd + dx * xdd + dy * ydd


@njit(cache=True, forceinline=False)
def _newton_projection(ref, tau, x, y, t_hi):
    """Newton steps on φ' = 0 from τ, each clamped to ±MAX_STEP and to [0, t_hi], s."""
    for _ in range(PROJECTION_STEPS):
        d1, d2 = _phi_derivatives(ref, tau, x, y)
        if d2 <= MIN_CURVATURE_OF_PHI:
            # Reference at rest (or φ not convex here): no Newton step is defined.
            break
        new = min(max(tau + min(max(-d1 / d2, -MAX_STEP), MAX_STEP), 0.0), t_hi)
        step = abs(new - tau)
        tau = new
        if step < NEWTON_TOL:
            break
    return tau


@njit(cache=True, forceinline=False)
def projection(ref, tau_prev, x, y):
    """Reference time of the point of the curve nearest the robot, warm-started (design §2.1).

    At most 3 Newton steps τ ← τ − φ'/φ'' on φ(τ) = ½|p_d(τ) − p|² from the previous
    projection, with φ' = (p_d − p)·ṗ_d and φ'' = |ṗ_d|² + (p_d − p)·p̈_d from the path's
    derivatives (``path_derivatives``). Each step is clamped to |Δτ| ≤ 0.5 s; if
    φ'' ≤ 1e-9 m²/s² the time is kept. The result is monotone, τ_p ≥ τ_prev (the robot never
    goes back along the path, which keeps the right branch where a curve crosses itself),
    and is clamped to the reference's end.

    Parameters
    ----------
    ref : Reference
    tau_prev : float
        Previous projection, s (≥ 0).
    x, y : float
        Robot position, m.

    Returns
    -------
    float
        τ_p in s, τ_prev ≤ τ_p ≤ t_N (:func:`reference_end`).
    """
    t_hi = reference_end(ref)
    tau = _newton_projection(ref, tau_prev, x, y, t_hi)
    return min(max(tau, tau_prev), t_hi)


@njit(cache=True, forceinline=False)
def initial_projection(ref, x, y, t_end):
    """First projection, without a warm start: coarse scan, then Newton (design §2.1).

    Scans τ ∈ [0, min(5 s, t_end, t_N)] every 0.05 s for the smallest |p_d(τ) − p|, then
    refines it with the Newton steps of :func:`projection` (not monotone here).

    Parameters
    ----------
    ref : Reference
    x, y : float
        Robot position, m.
    t_end : float
        Last time worth scanning, s (the run's duration, or ``inf``).

    Returns
    -------
    float
        τ_p in s, in [0, t_N].
    """
    t_ref = reference_end(ref)
    hi = min(SCAN_HORIZON, t_end, t_ref)
    n = math.floor(hi / SCAN_STEP + 1e-9)
    best_tau, best = 0.0, np.inf
    for j in range(n + 2):
        # The last sample is the window's end itself when it is off the grid.
        tau = min(j * SCAN_STEP, hi)
        x_d, y_d = path_derivatives(ref, tau)[:2]
        dist2 = (x_d - x) ** 2 + (y_d - y) ** 2
        if dist2 < best:
            best_tau, best = tau, dist2
    return _newton_projection(ref, best_tau, x, y, t_ref)


@njit(cache=True, forceinline=False)
def _lookahead_root(ref, tau_p, dist2_p, v_p, x, y, l_d):
    """:func:`lookahead` given d² = |p_d(τ_p) − p|² (m²) and v_d(τ_p) (m/s) at the projection."""
    t_ref = reference_end(ref)
    dist2 = l_d * l_d + dist2_p
    speed = max(v_p, V_FLOOR)
    hi = min(tau_p + LOOKAHEAD_WINDOW * l_d / speed, t_ref)
    tau = min(tau_p + l_d / speed, hi)
    for _ in range(LOOKAHEAD_STEPS):
        x_d, y_d, xd, yd = path_derivatives(ref, tau)[:4]
        dx, dy = x_d - x, y_d - y
        g = dx * dx + dy * dy - dist2
        dg = 2.0 * (dx * xd + dy * yd)
        if dg <= 0.0:
            # The distance does not grow here (reference at rest, or the curve turns back
            # towards the robot): keep the current time rather than step the wrong way.
            break
        new = min(max(tau - g / dg, tau_p), hi)
        step = abs(new - tau)
        tau = new
        if step < NEWTON_TOL:
            break
    return tau


@njit(cache=True, forceinline=False)
def lookahead(ref, tau_p, x, y, l_d):
    """Reference time of the look-ahead point (design §2.2).

    Solves g(τ) = |p_d(τ) − p|² − L² = 0 for τ > τ_p with L = √(L_d² + d²),
    d = |p_d(τ_p) − p|. On the path L = L_d; off it the target is about L_d of arc ahead of
    the projection, and a root exists since g(τ_p) = −L_d² < 0. Newton with
    g' = 2(p_d − p)·ṗ_d from τ_p + L_d/v_d(τ_p) (exact on a line), at most 8 steps, each
    kept in [τ_p, τ_p + 3L_d/max(v_d, 0.05)] and before the reference's end.

    Parameters
    ----------
    ref : Reference
    tau_p : float
        Projection, s (:func:`projection`).
    x, y : float
        Robot position, m.
    l_d : float
        Look-ahead distance L_d, m (> 0).

    Returns
    -------
    float
        τ_L in s, τ_p ≤ τ_L ≤ t_N.
    """
    x_p, y_p, xd_p, yd_p = path_derivatives(ref, tau_p)[:4]
    dist2_p = (x_p - x) ** 2 + (y_p - y) ** 2
    return _lookahead_root(ref, tau_p, dist2_p, math.sqrt(xd_p * xd_p + yd_p * yd_p), x, y, l_d)


@njit(cache=True, forceinline=False)
def lookahead_distance(v_d, lookahead_time, lookahead_min, lookahead_max):
    """Velocity-scaled look-ahead distance L_d = clamp(T_L v_d, L_min, L_max), m (Nav2).

    Nav2 scales by the measured speed; here the reference speed at the projection is used
    (smooth and free of sensor noise).
    """
    return min(max(lookahead_time * v_d, lookahead_min), lookahead_max)


@njit(cache=True, forceinline=False)
def along_track_lag(ref, tau_p, t, v_p):
    """Arc length e_s = ∫_{τ_p}^{t} v_d dτ by Simpson's rule, m (positive when behind).

    e_s ≈ (t − τ_p)/6 · (v_d(τ_p) + 4 v_d((τ_p + t)/2) + v_d(t)); exact for a speed
    that is a cubic in time (a constant one included). The upper limit is clamped to the
    reference's end (v_d = 0 past it).

    Parameters
    ----------
    ref : Reference
    tau_p, t : float
        Projection and current time, s.
    v_p : float
        v_d(τ_p), m/s (already evaluated by the caller).
    """
    t_u = min(t, reference_end(ref))
    v_mid = path_speed(ref, 0.5 * (tau_p + t_u))
    v_u = path_speed(ref, t_u)
    return (t_u - tau_p) / 6.0 * (v_p + 4.0 * v_mid + v_u)


@njit(cache=True, forceinline=False)
def arc_curvature(x, y, theta, x_l, y_l):
    """Curvature of the arc through the robot, tangent to its heading, ending at the target.

    κ = 2 y_L/(x_L² + y_L²), (x_L, y_L) the target in the robot frame (the rotation T_e of
    (33)); 0 if x_L² + y_L² < 1e-3 m² (Nav2's ``calculateCurvature``).

    Returns
    -------
    float
        κ in 1/m, positive to the left.
    """
    x_r, y_r, _ = tracking_error(x, y, theta, x_l, y_l, theta)
    chord2 = x_r * x_r + y_r * y_r
    if chord2 < MIN_CHORD2:
        return 0.0
    return 2.0 * y_r / chord2


@njit(cache=True, forceinline=False)
def regulated_speed(v_0, kappa, min_radius, regulated_min_speed):
    """Nav2's ``curvatureConstraint`` with its speed floor, design §2.4 step 2, m/s.

    R = 1/|κ|; if R < r_min the speed is scaled by R/r_min, but not below
    min(v₀, v_reg,min): the floor limits the regulation only and never raises the speed above
    v₀ (which carries the time-keeping term; Nav2 raises to the floor unconditionally).
    """
    if abs(kappa) * min_radius > 1.0:
        return max(v_0 / (abs(kappa) * min_radius), min(v_0, regulated_min_speed))
    return v_0


@njit(cache=True, forceinline=False)
def pursuit_arc(
    ref,
    t,
    x,
    y,
    theta,
    tau_p,
    lookahead_time,
    lookahead_min,
    lookahead_max,
    min_radius,
    regulated_min_speed,
    speed_gain,
    v_min,
    v_max,
    omega_max,
):
    """Unfiltered pursuit command at a known projection (design §2.2-2.4).

    L_d = clamp(T_L v_d(τ_p), L_min, L_max); target p_d(τ_L) from :func:`lookahead`;
    κ from :func:`arc_curvature`; then

    1. v₀ = clamp(v_d(τ_p) + k_s e_s, max(v_min, 0), v_max), e_s by :func:`along_track_lag`
       (pure pursuit does not reverse);
    2. v₁ = :func:`regulated_speed` (v₀, κ);
    3. ω = κ v₁; if |ω| > ω_max then ω = sign(κ) ω_max and v₁ = ω_max/|κ| (stay on the arc),
       and v₁ ≥ max(v_min, 0) last (leaves the arc only if v_min > ω_max/|κ|).

    For a reference that ends (waypoints), past its end t_N the feed-forward v_d(τ_p) is
    dropped, so v₀ = k_s e_s brings the robot to the last point, and within 0.02 m of it the
    command is v = ω = 0.

    Parameters
    ----------
    ref : Reference
    t : float
        Current time, s.
    x, y, theta : float
        Robot pose (estimate), m, m, rad.
    tau_p : float
        Projection, s.
    lookahead_time, lookahead_min, lookahead_max : float
        T_L s, L_min m, L_max m.
    min_radius : float
        r_min, m.
    regulated_min_speed : float
        v_reg,min, m/s.
    speed_gain : float
        k_s, 1/s.
    v_min, v_max : float
        Bounds of v, m/s.
    omega_max : float
        Bound of |ω|, rad/s.

    Returns
    -------
    tuple of float
        (v₁ m/s, ω₁ rad/s, κ 1/m, τ_L s), with v₁ ∈ [max(v_min, 0), v_max], |ω₁| ≤ ω_max.
    """
    v_lo = max(v_min, 0.0)
    t_ref = reference_end(ref)
    x_p, y_p, xd_p, yd_p = path_derivatives(ref, tau_p)[:4]
    v_p = math.sqrt(xd_p * xd_p + yd_p * yd_p)
    if t >= t_ref:
        x_n, y_n = path_derivatives(ref, t_ref)[:2]
        if math.hypot(x_n - x, y_n - y) < STOP_RADIUS:
            return 0.0, 0.0, 0.0, t_ref
    l_d = lookahead_distance(v_p, lookahead_time, lookahead_min, lookahead_max)
    tau_l = _lookahead_root(ref, tau_p, (x_p - x) ** 2 + (y_p - y) ** 2, v_p, x, y, l_d)
    x_l, y_l = path_derivatives(ref, tau_l)[:2]
    kappa = arc_curvature(x, y, theta, x_l, y_l)
    feed_forward = v_p if t < t_ref else 0.0
    e_s = along_track_lag(ref, tau_p, t, v_p)
    v_0 = min(max(feed_forward + speed_gain * e_s, v_lo), v_max)
    v_1 = regulated_speed(v_0, kappa, min_radius, regulated_min_speed)
    omega_1 = kappa * v_1
    if abs(omega_1) > omega_max:
        omega_1 = math.copysign(omega_max, kappa)
        v_1 = omega_max / abs(kappa)
    return max(v_1, v_lo), omega_1, kappa, tau_l


@njit(cache=True, forceinline=False)
def command_filter(v_1, omega_1, v_f, omega_f, period, filter_time):
    """First-order command filter, forward Euler at the control period (design §2.5).

    v_r = v_f,  v̇_r = (v₁ − v_f)/τ,  v_f ← v_f + T v̇_r  (the same for ω), τ = max(τ_f, T).
    With the ramp hold v_r(t) = v_r + v̇_r (t − t_k) the command is continuous, piecewise
    linear, v̇_r is its exact derivative, and v_r(t_k + s) = (1 − s/τ) v_f + (s/τ) v₁ for
    s ∈ [0, T] is a convex combination (T ≤ τ), so it stays within any bounds v_f and v₁ obey.

    Parameters
    ----------
    v_1, omega_1 : float
        Filter inputs (the pursuit command), m/s, rad/s.
    v_f, omega_f : float
        Filter state, m/s, rad/s.
    period : float
        Control period T, s.
    filter_time : float
        τ_f, s; raised to T if smaller (a larger step would overshoot v₁).

    Returns
    -------
    tuple of float
        (v_r m/s, ω_r rad/s, v̇_r m/s², ω̇_r rad/s², v_f m/s, ω_f rad/s): the command now, its
        rates, and the filter state at the next update.
    """
    tau = max(filter_time, period)
    v_dot = (v_1 - v_f) / tau
    omega_dot = (omega_1 - omega_f) / tau
    return v_f, omega_f, v_dot, omega_dot, v_f + period * v_dot, omega_f + period * omega_dot


@njit(cache=True, forceinline=False)
def pursuit_command(
    ref,
    t,
    period,
    x,
    y,
    theta,
    v_hat,
    omega_hat,
    tau_p,
    v_f,
    omega_f,
    first,
    lookahead_time,
    lookahead_min,
    lookahead_max,
    min_radius,
    regulated_min_speed,
    speed_gain,
    filter_time,
    v_min,
    v_max,
    omega_max,
):
    """Regulated pure pursuit command and its rates at one control update (design §2).

    :func:`projection` (or :func:`initial_projection` on the first call), :func:`pursuit_arc`,
    then :func:`command_filter`. On the first call the filter starts at the clamped velocity
    estimate, so the command has no jump (e_v = 0 at the start if the estimate is in bounds).
    The outputs feed the torque law (55, 56) and the ramp hold between updates; every value
    of the ramp over the next period obeys v ∈ [max(v_min, 0), v_max], |ω| ≤ ω_max.

    Parameters
    ----------
    ref : Reference
    t : float
        Current time, s.
    period : float
        Control period T, s.
    x, y, theta : float
        Pose estimate, m, m, rad.
    v_hat, omega_hat : float
        Twist estimate, m/s, rad/s (read on the first call only).
    tau_p, v_f, omega_f : float
        State from the previous call (s, m/s, rad/s); ignored when ``first``.
    first : bool
        The first call of a run.
    lookahead_time, lookahead_min, lookahead_max, min_radius, regulated_min_speed, speed_gain
        As in :func:`pursuit_arc` (``Gains.pp_*``).
    filter_time : float
        τ_f, s.
    v_min, v_max, omega_max : float
        Bounds, m/s, m/s, rad/s.

    Returns
    -------
    tuple of 7 float
        (v_r m/s, ω_r rad/s, v̇_r m/s², ω̇_r rad/s², τ_p s, v_f m/s, ω_f rad/s): the command,
        its rates, and the state to pass to the next call.
    """
    v_lo = max(v_min, 0.0)
    if first:
        tau_p = initial_projection(ref, x, y, np.inf)
        v_f = min(max(v_hat, v_lo), v_max)
        omega_f = min(max(omega_hat, -omega_max), omega_max)
    else:
        tau_p = projection(ref, tau_p, x, y)
    v_1, omega_1, _, _ = pursuit_arc(
        ref,
        t,
        x,
        y,
        theta,
        tau_p,
        lookahead_time,
        lookahead_min,
        lookahead_max,
        min_radius,
        regulated_min_speed,
        speed_gain,
        v_min,
        v_max,
        omega_max,
    )
    v_r, omega_r, v_dot, omega_dot, v_next, omega_next = command_filter(
        v_1, omega_1, v_f, omega_f, period, filter_time
    )
    return v_r, omega_r, v_dot, omega_dot, tau_p, v_next, omega_next
