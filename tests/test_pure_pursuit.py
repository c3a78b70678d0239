"""Regulated pure pursuit (design §2): projection, look-ahead, arc, bounds, filter, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from neurotrack.control.pure_pursuit import (
    STOP_RADIUS,
    command_filter,
    initial_projection,
    lookahead,
    projection,
    pursuit_arc,
    pursuit_command,
    reference_end,
)
from neurotrack.reference import reference_from_config, reference_state
from neurotrack.scenario import (
    CircleReference,
    Figure8Reference,
    LineReference,
    WaypointsReference,
)

# The presets' curves (report circle, line, figure8) and a waypoint spline, which ends.
CONFIGS = {
    "circle": CircleReference(radius=2.0, speed=0.5),
    "line": LineReference(start=[1.0, 2.0], heading=2.5, speed=0.4),
    "figure8": Figure8Reference(),
    "waypoints": WaypointsReference(points=[[0, 0], [2, 1], [3, 3], [1, 4], [-1, 2]], speed=0.5),
}
CURVES = {kind: reference_from_config(cfg) for kind, cfg in CONFIGS.items()}
SMOOTH = ("circle", "line", "figure8")

# Gains.pp_* defaults and the scenario's bounds (v_min 0, v_max 1 m/s, ω_max 2.5 rad/s).
GAINS = dict(
    lookahead_time=1.5,
    lookahead_min=0.3,
    lookahead_max=0.9,
    min_radius=0.9,
    regulated_min_speed=0.25,
    speed_gain=2.0,
    filter_time=0.05,
    v_min=0.0,
    v_max=1.0,
    omega_max=2.5,
)
ARC_GAINS = {k: v for k, v in GAINS.items() if k != "filter_time"}


def path(kind, t):
    """Oracle curves, written out independently of ``neurotrack.reference``: (..., 2) in m."""
    cfg, t = CONFIGS[kind], np.asarray(t, dtype=float)
    if kind == "circle":
        phase = cfg.start_angle + cfg.speed * t / cfg.radius
        xy = [cfg.radius * np.cos(phase), cfg.radius * np.sin(phase)]
    elif kind == "line":
        xy = [cfg.speed * t * math.cos(cfg.heading), cfg.speed * t * math.sin(cfg.heading)]
    else:
        w = 2.0 * math.pi / cfg.period
        xy = [cfg.amplitude_x * np.sin(w * t), cfg.amplitude_y * np.sin(2.0 * w * t)]
    start = cfg.start if kind == "line" else cfg.center
    return np.stack([xy[0] + start[0], xy[1] + start[1]], axis=-1)


def dist2(kind, t, p):
    return np.sum((path(kind, t) - p) ** 2, axis=-1)


def scan_argmin(kind, p, lo, hi):
    """Oracle: nearest time in [lo, hi] by a scan every 1e-4 s, refined by Brent's method."""
    grid = np.linspace(lo, hi, int((hi - lo) / 1e-4) + 1)
    j = int(np.argmin(dist2(kind, grid, p)))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(
        lambda t: float(dist2(kind, t, p)),
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-12},
    )
    return float(res.x)


def near_path(draw, kind, lo, hi, offset):
    """A point within ``offset`` m (per axis) of the curve at a random time in [lo, hi]."""
    tau = draw(st.floats(lo, hi))
    dx = draw(st.floats(-offset, offset))
    dy = draw(st.floats(-offset, offset))
    return tau, path(kind, tau) + np.array([dx, dy])


def position(ref, tau):
    return np.array(reference_state(ref, tau)[:2])


def test_oracle_curves_are_the_references():
    t = np.linspace(0.0, 40.0, 101)
    for kind in SMOOTH:
        got = np.array([position(CURVES[kind], s) for s in t])
        np.testing.assert_allclose(got, path(kind, t), rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("kind", SMOOTH)
def test_projection_is_the_nearest_point(kind):
    ref = CURVES[kind]

    # Within 0.3 m per axis of the curve (its radius of curvature is ≥ 0.5 m), warm-started up to
    # one 20 Hz control period at 1 m/s behind, as the loop calls it.
    @given(st.data())
    def check(data):
        tau0, p = near_path(data.draw, kind, 1.0, 40.0, 0.3)
        expected = scan_argmin(kind, p, tau0 - 1.0, tau0 + 1.0)
        # Off the tight ends of the figure eight a point 0.4 m out can be nearer to a point
        # more than 1 s away; the oracle's window must hold the minimum.
        assume(tau0 - 0.99 < expected < tau0 + 0.99)
        lag = data.draw(st.floats(0.0, 0.05))
        got = projection(ref, max(expected - lag, 0.0), p[0], p[1])
        # Near the minimum the distance is flat to rounding, so the oracle's time is good to
        # ~1e-7 s only: the projection must be as near as the oracle's point, and close to it.
        assert dist2(kind, got, p) <= dist2(kind, expected, p) * (1 + 1e-12) + 1e-15
        assert got == pytest.approx(expected, abs=1e-6)

    check()


@pytest.mark.parametrize("kind", SMOOTH)
def test_initial_projection_is_the_nearest_point(kind):
    ref = CURVES[kind]

    # Near the first 5 s of the curve (the scan's window; the Newton steps may leave it).
    @given(st.data())
    def check(data):
        tau0, p = near_path(data.draw, kind, 0.2, 4.8, 0.3)
        expected = scan_argmin(kind, p, 0.0, tau0 + 2.0)
        assume(expected < tau0 + 1.99)
        got = initial_projection(ref, p[0], p[1], np.inf)
        # As in the warm-started test: as near as the oracle's point, and close to its time.
        assert dist2(kind, got, p) <= dist2(kind, expected, p) * (1 + 1e-12) + 1e-15
        assert got == pytest.approx(expected, abs=1e-6)

    check()


def test_initial_projection_behind_the_start_is_the_start():
    ref = reference_from_config(LineReference(heading=0.0, speed=0.5))
    assert initial_projection(ref, -1.0, 0.3, np.inf) == 0.0


@pytest.mark.parametrize("kind", list(CURVES))
@given(x=st.floats(-8.0, 8.0), y=st.floats(-8.0, 8.0), tau_prev=st.floats(0.0, 40.0))
def test_projection_is_monotone_and_ends_with_the_reference(kind, x, y, tau_prev):
    ref = CURVES[kind]
    t_n = reference_end(ref)
    got = projection(ref, tau_prev, x, y)
    assert min(tau_prev, t_n) <= got <= t_n


@pytest.mark.parametrize("kind", SMOOTH)
def test_projection_of_a_robot_on_the_path_is_the_time(kind):
    # Moving with the reference, warm-started every 0.05 s: through the figure eight's
    # crossing at t = 15 s the projection keeps the branch it is on.
    ref = CURVES[kind]
    tau = initial_projection(ref, *path(kind, 0.0), np.inf)
    for t in np.arange(0.05, 30.0, 0.05):
        tau = projection(ref, tau, *path(kind, t))
        assert tau == pytest.approx(t, abs=1e-9)


@pytest.mark.parametrize("kind", SMOOTH)
def test_lookahead_point_is_at_the_target_distance(kind):
    ref = CURVES[kind]

    @given(st.data())
    def check(data):
        tau0, p = near_path(data.draw, kind, 1.0, 40.0, 0.3)
        tau_p = scan_argmin(kind, p, tau0 - 1.0, tau0 + 1.0)
        assume(tau0 - 0.99 < tau_p < tau0 + 0.99)
        l_d = data.draw(st.floats(0.3, 0.9))
        target2 = l_d**2 + dist2(kind, tau_p, p)
        tau_l = lookahead(ref, tau_p, p[0], p[1], l_d)
        assert tau_l > tau_p
        assert math.sqrt(dist2(kind, tau_l, p)) == pytest.approx(math.sqrt(target2), abs=1e-9)
        # The first such point ahead: closer than the target distance all the way to it.
        assert np.all(dist2(kind, np.linspace(tau_p, tau_l, 200)[1:-1], p) < target2)

    check()


@settings(max_examples=100)
@given(
    radius=st.floats(0.3, 5.0),
    speed=st.floats(0.1, 1.0),
    phase=st.floats(-math.pi, math.pi),
    t=st.floats(0.0, 30.0),
)
def test_on_a_circle_the_pursuit_arc_is_the_circle(radius, speed, phase, t):
    # The look-ahead point exists on the circle only if L_d fits in its diameter.
    l_d = min(max(GAINS["lookahead_time"] * speed, GAINS["lookahead_min"]), GAINS["lookahead_max"])
    assume(l_d < 2.0 * radius)
    ref = reference_from_config(CircleReference(radius=radius, speed=speed, start_angle=phase))
    x, y, theta, v_d, omega_d = reference_state(ref, t)[:5]
    tau_p = projection(ref, t, x, y)
    gains = dict(ARC_GAINS, omega_max=10.0, v_max=2.0)
    v_1, omega_1, kappa, _ = pursuit_arc(ref, t, x, y, theta, tau_p, *gains.values())
    assert tau_p == pytest.approx(t, abs=1e-9)
    assert kappa == pytest.approx(1.0 / radius, rel=1e-9)
    # On schedule (e_s = 0) the speed is v_d, regulated by R/r_min on turns tighter than r_min.
    r_min, floor = gains["min_radius"], gains["regulated_min_speed"]
    expected_v = v_d if radius >= r_min else max(v_d * radius / r_min, min(v_d, floor))
    assert v_1 == pytest.approx(expected_v, rel=1e-9)
    assert omega_1 == pytest.approx(expected_v / radius, rel=1e-9)
    if radius >= r_min:
        # The steady state: the filter at the reference's twist stays there, with zero rates.
        out = pursuit_command(
            ref, t, 0.01, x, y, theta, 0.0, 0.0, tau_p, v_d, omega_d, False, *GAINS.values()
        )
        assert out[0] == v_d and out[1] == omega_d
        assert out[2] == pytest.approx(0.0, abs=1e-8)
        assert out[3] == pytest.approx(0.0, abs=1e-8)


def bounds_gains(draw):
    v_max = draw(st.floats(0.2, 2.0))
    return dict(
        lookahead_time=draw(st.floats(0.5, 3.0)),
        lookahead_min=draw(st.floats(0.1, 0.5)),
        lookahead_max=draw(st.floats(0.5, 1.5)),
        min_radius=draw(st.floats(0.0, 2.0)),
        regulated_min_speed=draw(st.floats(0.0, 0.5)),
        speed_gain=draw(st.floats(0.0, 5.0)),
        filter_time=draw(st.floats(0.01, 0.2)),
        v_min=draw(st.floats(-1.0, 0.9 * v_max)),
        v_max=v_max,
        omega_max=draw(st.floats(0.2, 4.0)),
    )


@pytest.mark.parametrize("kind", list(CURVES))
def test_commands_stay_within_the_bounds(kind):
    ref = CURVES[kind]

    # Anywhere, any heading (far off the path, behind it, facing away), any filter state in
    # bounds, control periods shorter and longer than τ_f.
    @settings(max_examples=200)
    @given(st.data())
    def check(data):
        g = bounds_gains(data.draw)
        v_lo, v_hi, w_hi = max(g["v_min"], 0.0), g["v_max"], g["omega_max"]
        first = data.draw(st.booleans())
        period = data.draw(st.floats(0.001, 0.3))
        args = (
            data.draw(st.floats(0.0, 40.0)),  # t
            period,
            data.draw(st.floats(-8.0, 8.0)),  # x
            data.draw(st.floats(-8.0, 8.0)),  # y
            data.draw(st.floats(-math.pi, math.pi)),  # θ
            data.draw(st.floats(-3.0, 3.0)),  # v̂
            data.draw(st.floats(-6.0, 6.0)),  # ω̂
            data.draw(st.floats(0.0, 40.0)),  # τ_p
            data.draw(st.floats(v_lo, v_hi)),  # v_f
            data.draw(st.floats(-w_hi, w_hi)),  # ω_f
            first,
        )
        v_r, w_r, v_dot, w_dot, tau_p, v_f, w_f = pursuit_command(ref, *args, *g.values())
        assert all(map(math.isfinite, (v_r, w_r, v_dot, w_dot, tau_p, v_f, w_f)))
        # The ramp hold over the next period, its end included.
        for s in np.linspace(0.0, period, 5):
            assert v_lo - 1e-12 <= v_r + s * v_dot <= v_hi + 1e-12
            assert abs(w_r + s * w_dot) <= w_hi + 1e-12
        assert v_lo - 1e-12 <= v_f <= v_hi + 1e-12 and abs(w_f) <= w_hi + 1e-12

    check()


@given(
    v_1=st.floats(-2.0, 2.0),
    w_1=st.floats(-3.0, 3.0),
    v_0=st.floats(-2.0, 2.0),
    w_0=st.floats(-3.0, 3.0),
    period=st.floats(0.001, 0.1),
    filter_time=st.floats(0.001, 0.2),
)
def test_command_filter_is_forward_euler_and_its_rate_is_the_ramp_slope(
    v_1, w_1, v_0, w_0, period, filter_time
):
    # Constant input: v_f,k = v₁ + (v_f,0 − v₁)(1 − T/τ)^k, τ = max(τ_f, T) (closed form of
    # the Euler recursion); each update's command plus T times its rate is the next command.
    tau = max(filter_time, period)
    v_f, w_f = v_0, w_0
    prev = None
    for k in range(6):
        v_r, w_r, v_dot, w_dot, v_f, w_f = command_filter(v_1, w_1, v_f, w_f, period, filter_time)
        decay = (1.0 - period / tau) ** k
        assert v_r == pytest.approx(v_1 + (v_0 - v_1) * decay, abs=1e-12)
        assert w_r == pytest.approx(w_1 + (w_0 - w_1) * decay, abs=1e-12)
        assert v_dot == pytest.approx((v_1 - v_r) / tau, rel=1e-12, abs=1e-12)
        if prev is not None:
            assert v_r == pytest.approx(prev[0] + period * prev[2], abs=1e-14)
            assert w_r == pytest.approx(prev[1] + period * prev[3], abs=1e-14)
        prev = (v_r, w_r, v_dot, w_dot)


@pytest.mark.parametrize("kind", SMOOTH)
def test_first_call_is_bumpless_and_the_state_advances_by_the_rates(kind):
    ref = CURVES[kind]
    x, y, theta = 0.3, -0.7, 1.0
    period = 0.01
    out = pursuit_command(
        ref, 0.0, period, x, y, theta, 0.4, -0.3, 9.0, 7.0, 7.0, True, *GAINS.values()
    )
    v_r, w_r, v_dot, w_dot, tau_p, v_f, w_f = out
    assert (v_r, w_r) == (0.4, -0.3)
    assert tau_p == initial_projection(ref, x, y, np.inf)
    assert v_f == v_r + period * v_dot and w_f == w_r + period * w_dot
    # Over-range estimates start at the bounds.
    out = pursuit_command(
        ref, 0.0, period, x, y, theta, 3.0, -9.0, 0.0, 0.0, 0.0, True, *GAINS.values()
    )
    assert out[:2] == (GAINS["v_max"], -GAINS["omega_max"])


def simulate(ref, pose, duration, dt=0.01, gains=GAINS):
    """Kinematic unicycle (x' = v cos θ, y' = v sin θ, θ' = ω), RK4, control every step.

    Between updates the command is the ramp v_r + v̇_r (t − t_k) (the loop's ramp hold); the
    controller reads the true state, and its twist estimate is the command the robot follows.
    Returns the times, the position error |p − p_d(t)| and the commands (n + 1, 2).
    """
    x, y, th = pose
    v = w = tau_p = v_f = w_f = 0.0
    n = int(round(duration / dt))
    err = np.empty(n + 1)
    cmd = np.empty((n + 1, 2))
    for k in range(n + 1):
        t = k * dt
        v_r, w_r, v_dot, w_dot, tau_p, v_f, w_f = pursuit_command(
            ref, t, dt, x, y, th, v, w, tau_p, v_f, w_f, k == 0, *gains.values()
        )
        x_d, y_d = reference_state(ref, t)[:2]
        err[k] = math.hypot(x_d - x, y_d - y)
        cmd[k] = v_r, w_r

        def f(s, th_s, v_r=v_r, w_r=w_r, v_dot=v_dot, w_dot=w_dot):
            vs = v_r + v_dot * s
            return vs * math.cos(th_s), vs * math.sin(th_s), w_r + w_dot * s

        k1 = f(0.0, th)
        k2 = f(dt / 2, th + dt / 2 * k1[2])
        k3 = f(dt / 2, th + dt / 2 * k2[2])
        k4 = f(dt, th + dt * k3[2])
        x += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        y += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        th += dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        v, w = v_f, w_f
    return np.arange(n + 1) * dt, err, cmd


# (curve, start pose as in the presets, duration s, settling time s, bound m): the bound is
# twice the largest error measured after the settling time. On the figure eight pure pursuit
# cuts the tight ends (radius of curvature 0.5 m < L_d): it keeps a cross-track error.
CONVERGENCE = {
    "circle": (CircleReference(radius=2.0, speed=0.5), (1.5, -0.5, 0.0), 15.0, 8.0, 6e-4),
    "line": (LineReference(), (0.0, -1.0, -0.5), 15.0, 10.0, 3e-3),
    "figure8": (Figure8Reference(), (-0.5, -0.5, 0.0), 40.0, 5.0, 0.17),
}


@pytest.mark.parametrize("kind", list(CONVERGENCE))
def test_converges_from_an_offset_start(kind):
    cfg, pose, duration, settle, bound = CONVERGENCE[kind]
    t, err, cmd = simulate(reference_from_config(cfg), pose, duration)
    assert err[0] > 0.5
    assert err[t >= settle].max() < bound
    assert cmd[:, 0].min() >= 0.0 and cmd[:, 0].max() <= GAINS["v_max"]
    assert np.abs(cmd[:, 1]).max() <= GAINS["omega_max"]


def test_stops_at_the_end_of_a_waypoint_reference():
    ref = CURVES["waypoints"]
    t_n = reference_end(ref)
    t, err, cmd = simulate(ref, (0.0, -0.3, 0.0), t_n + 10.0)
    # Past t_N the error is the distance to the last point. The robot arrives on time at
    # v_d = 0.5 m/s, the command steps to 0 within STOP_RADIUS, and the filter lets it coast
    # about v_d τ_f = 0.025 m further (measured 0.027 m); then it stays at rest.
    assert err[-1] < STOP_RADIUS + 0.03
    assert np.abs(cmd[t >= t_n + 5.0]).max() < 1e-6
