"""Reference curves: analytic derivatives against finite differences; the zero-speed rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.reference import (
    reference_from_config,
    reference_state,
    reference_table,
    sample_reference,
)
from neurotrack.scenario import (
    CircleReference,
    Figure8Reference,
    LineReference,
    SharpTurnReference,
    SinusoidReference,
    WaypointsReference,
)

CURVES = {
    "circle": CircleReference(radius=1.5, speed=0.7, center=[1.0, -2.0], start_angle=0.4),
    "figure8": Figure8Reference(amplitude_x=2.0, amplitude_y=1.2, period=20.0),
    "line": LineReference(start=[1.0, 2.0], heading=2.5, speed=0.4),
    "sinusoid": SinusoidReference(speed=0.6, amplitude=0.8, wavelength=5.0),
    "sharp_turn": SharpTurnReference(
        speed=0.5, leg_length=2.0, turn_angle=-2.0, turn_radius=0.3, heading=0.3
    ),
    "waypoints": WaypointsReference(points=[[0, 0], [2, 1], [3, 3], [1, 4], [-1, 2]], speed=0.5),
}


def _smooth_times(kind, ref):
    """Times away from the junctions where a piecewise curve's derivatives jump."""
    if kind == "sharp_turn":
        return st.floats(0.05, 3.9) | st.floats(4.1, 5.1) | st.floats(5.3, 30.0)
    if kind == "waypoints":
        knots = ref.knots
        return st.integers(0, len(knots) - 2).flatmap(
            lambda i: st.floats(knots[i] + 0.01, knots[i + 1] - 0.01)
        )
    return st.floats(0.01, 60.0)


@pytest.mark.parametrize("kind", list(CURVES))
def test_rates_match_finite_differences(kind):
    ref = reference_from_config(CURVES[kind])
    h = 1e-5

    @given(_smooth_times(kind, ref))
    def check(t):
        x, y, th, v, w, v_dot, w_dot = reference_state(ref, t)
        ahead, behind = reference_state(ref, t + h), reference_state(ref, t - h)
        # Independent of (35): the position's own rate gives speed and heading.
        dx = (ahead[0] - behind[0]) / (2 * h)
        dy = (ahead[1] - behind[1]) / (2 * h)
        assert v == pytest.approx(math.hypot(dx, dy), abs=1e-6)
        assert abs(wrap_angle(th - math.atan2(dy, dx))) < 1e-6
        assert w == pytest.approx(wrap_angle(ahead[2] - behind[2]) / (2 * h), abs=1e-5)
        assert v_dot == pytest.approx((ahead[3] - behind[3]) / (2 * h), abs=1e-5)
        assert w_dot == pytest.approx((ahead[4] - behind[4]) / (2 * h), abs=1e-4)

    check()


def test_circle_is_a_circle():
    cfg = CURVES["circle"]
    s = sample_reference(reference_from_config(cfg), np.linspace(0, 40, 201))
    np.testing.assert_allclose(np.hypot(s[:, 0] - 1.0, s[:, 1] + 2.0), cfg.radius, rtol=1e-12)
    np.testing.assert_allclose(s[:, 3], cfg.speed, rtol=1e-12)
    np.testing.assert_allclose(s[:, 4], cfg.speed / cfg.radius, rtol=1e-12)


def test_figure8_speed_never_vanishes():
    s = sample_reference(reference_from_config(CURVES["figure8"]), np.linspace(0, 20, 20001))
    assert s[:, 3].min() > 0.1


def test_sharp_turn_geometry():
    cfg = CURVES["sharp_turn"]
    ref = reference_from_config(cfg)
    t_arc = cfg.turn_radius * abs(cfg.turn_angle) / cfg.speed
    t1 = cfg.leg_length / cfg.speed
    mid = reference_state(ref, t1 + 0.5 * t_arc)
    assert mid[4] == pytest.approx(-cfg.speed / cfg.turn_radius)
    after = reference_state(ref, t1 + t_arc + 1.0)
    assert after[2] == pytest.approx(wrap_angle(cfg.heading + cfg.turn_angle))
    assert after[4] == 0.0
    # Continuous position across both junctions.
    for tj in (t1, t1 + t_arc):
        a, b = reference_state(ref, tj - 1e-9), reference_state(ref, tj + 1e-9)
        assert math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-8


def test_waypoints_pass_through_points_and_stop():
    cfg = CURVES["waypoints"]
    ref = reference_from_config(cfg)
    pts = np.array(cfg.points, dtype=float)
    s = sample_reference(ref, ref.knots)
    np.testing.assert_allclose(s[:, :2], pts, atol=1e-12)
    np.testing.assert_allclose(s[[0, -1], 3], cfg.speed, rtol=1e-12)
    end = reference_state(ref, ref.knots[-1] + 5.0)
    assert end[:2] == pytest.approx(tuple(pts[-1]))
    assert end[3:] == (0.0, 0.0, 0.0, 0.0)
    last_chord = pts[-1] - pts[-2]
    assert end[2] == pytest.approx(math.atan2(last_chord[1], last_chord[0]))


@given(st.floats(0.0, 100.0), st.floats(-3.0, 3.0))
def test_zero_speed_reference_is_defined(t, heading):
    """A line with speed 0 (a set-point): ω_d is 0, not 0/0, and θ_d is the heading."""
    ref = reference_from_config(LineReference(start=[1.0, 1.0], heading=heading, speed=0.0))
    x, y, th, v, w, v_dot, w_dot = reference_state(ref, t)
    assert (x, y, v, w, v_dot, w_dot) == (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert th == heading


@pytest.mark.parametrize("kind", list(CURVES))
def test_the_table_a_batch_shares_is_the_reference_at_each_step(kind):
    """Row k of ``reference_table`` is ``reference_state`` at t = k·dt, bit for bit (the
    single run's loop computes the latter, a batch's robots read the former)."""
    ref = reference_from_config(CURVES[kind])
    dt, n = 0.01, 1500
    table = reference_table(ref, dt, n)
    assert table.shape == (n + 1, 7)
    for k in range(n + 1):
        assert tuple(table[k]) == reference_state(ref, k * dt)
