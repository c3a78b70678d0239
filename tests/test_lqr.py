"""LQR on the linearised error dynamics (report eq. 34): model, gains, schedule, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.control.lqr import (
    error_matrices,
    gain_schedule,
    lqr_gain,
    lqr_law,
    scheduled_gain,
)
from neurotrack.control.tracking_error import error_rates

Q = np.array([4.0, 6.25, 1.0])
R = np.array([1.0, 1.0])


def rates(z, v_d, omega_d):
    """(34) as a function of z = [e_D, e_L, e_θ, u₁, u₂]: v = v_d cos e_θ + u₁, ω = ω_d + u₂."""
    e_d, e_l, e_theta, u1, u2 = z
    return np.array(
        error_rates(e_d, e_l, e_theta, v_d * math.cos(e_theta) + u1, omega_d + u2, v_d, omega_d)
    )


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 2.0), st.floats(-2.0, 2.0))
def test_matrices_are_the_jacobian_of_the_error_rates(v_d, omega_d):
    h = 1e-6
    jac = np.empty((3, 5))
    for k in range(5):
        dz = np.zeros(5)
        dz[k] = h
        jac[:, k] = (rates(dz, v_d, omega_d) - rates(-dz, v_d, omega_d)) / (2.0 * h)
    a, b = error_matrices(v_d, omega_d)
    np.testing.assert_allclose(jac[:, :3], a, rtol=0.0, atol=1e-7)
    np.testing.assert_allclose(jac[:, 3:], b, rtol=0.0, atol=1e-7)


@pytest.fixture(scope="module")
def schedule():
    return gain_schedule((0.1, 1.0), (-1.0, 1.0), Q, R)


def closed_loop(k, v_d, omega_d):
    a, b = error_matrices(v_d, omega_d)
    return a - b @ k


def test_closed_loop_is_stable_at_nodes_and_cell_midpoints(schedule):
    v, w = schedule.v_axis, schedule.w_axis
    v_mid, w_mid = (v[:-1] + v[1:]) / 2.0, (w[:-1] + w[1:]) / 2.0
    for v_set in (v, v_mid):
        for w_set in (w, w_mid):
            for v_d in v_set:
                for omega_d in w_set:
                    k = scheduled_gain(schedule, v_d, omega_d)
                    eig = np.linalg.eigvals(closed_loop(k, v_d, omega_d))
                    assert eig.real.max() < 0.0, (v_d, omega_d, eig)


def test_scheduled_gain_at_nodes_is_a_fresh_riccati_solve(schedule):
    for v_d in schedule.v_axis:
        for omega_d in schedule.w_axis:
            a = np.array([[0.0, omega_d, 0.0], [-omega_d, 0.0, v_d], [0.0, 0.0, 0.0]])
            b = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, -1.0]])
            x = scipy.linalg.solve_continuous_are(a, b, np.diag(Q), np.diag(R))
            expected = np.diag(1.0 / R) @ b.T @ x
            got = scheduled_gain(schedule, v_d, omega_d)
            np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)


def test_zero_width_axis_gets_one_node_and_clamps():
    s = gain_schedule((0.5, 0.5), (0.2, 0.2), Q, R)
    assert s.v_axis.shape == (1,) and s.w_axis.shape == (1,)
    np.testing.assert_allclose(scheduled_gain(s, 3.0, -1.0), lqr_gain(0.5, 0.2, Q, R)[0])
    # Below the floor the gain is the one at v_floor.
    s = gain_schedule((0.0, 1.0), (-1.0, 1.0), Q, R, n_v=3, n_w=3, v_floor=0.05)
    assert s.v_axis[0] == 0.05
    np.testing.assert_array_equal(scheduled_gain(s, 0.0, 0.3), scheduled_gain(s, 0.05, 0.3))


@given(st.floats(0.05, 2.0), st.floats(0.1, 10.0), st.floats(0.1, 10.0), st.floats(0.1, 10.0))
def test_straight_line_gain_is_the_decoupled_closed_form(v_d, q_d, q_l, q_theta):
    # At ω_d = 0 the e_D channel (ė_D = -u₁) and the (e_L, e_θ) channel (ė_L = v_d e_θ,
    # ė_θ = -u₂) decouple. Scalar CARE -x²/r + q = 0 gives K₁₁ = -√(q_D/r_v). The 2-D CARE gives
    # x₁₂ = √(q_L r_ω), x₂₂ = √(r_ω (q_θ + 2 v_d x₁₂)), x₁₁ = x₁₂ x₂₂ / (r_ω v_d), and
    # K₂ = -[x₁₂, x₂₂] / r_ω.
    r_v, r_w = 0.5, 2.0
    k, x = lqr_gain(v_d, 0.0, [q_d, q_l, q_theta], [r_v, r_w])
    x12 = math.sqrt(q_l * r_w)
    x22 = math.sqrt(r_w * (q_theta + 2.0 * v_d * x12))
    k_expected = np.array(
        [[-math.sqrt(q_d / r_v), 0.0, 0.0], [0.0, -x12 / r_w, -x22 / r_w]],
    )
    x_expected = np.array(
        [
            [math.sqrt(q_d * r_v), 0.0, 0.0],
            [0.0, x12 * x22 / (r_w * v_d), x12],
            [0.0, x12, x22],
        ]
    )
    np.testing.assert_allclose(k, k_expected, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(x, x_expected, rtol=1e-8, atol=1e-10)


def test_default_weights_give_the_design_gains():
    k, _ = lqr_gain(0.5, 0.0, Q, R)
    assert k[0, 0] == pytest.approx(-2.0)
    assert k[1, 1] == pytest.approx(-2.5)
    assert k[1, 2] == pytest.approx(-math.sqrt(1.0 + 2.0 * 0.5 * 2.5))


@pytest.mark.parametrize(("v_d", "omega_d"), [(0.5, 0.0), (0.5, 0.8), (0.1, -1.0), (1.0, 1.0)])
def test_linear_closed_loop_converges_from_an_offset(v_d, omega_d):
    k, _ = lqr_gain(v_d, omega_d, Q, R)
    a_cl = closed_loop(k, v_d, omega_d)
    e0 = np.array([0.3, -0.4, 0.5])
    for t in (5.0, 10.0, 20.0):
        e = scipy.linalg.expm(a_cl * t) @ e0
        assert np.linalg.norm(e) < np.linalg.norm(e0) * math.exp(-0.1 * t)


@given(
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 2.0),
    st.floats(-2.0, 2.0),
)
def test_command_is_feed_forward_minus_gain_times_s(e_d, e_l, e_theta, v_d, omega_d):
    k = np.arange(6.0).reshape(2, 3) - 2.5
    s = np.array([e_d, e_l, math.sin(e_theta)])
    # A one-node schedule holding k; the error's rates do not enter the command.
    one = np.zeros(1)
    v_r, omega_r, _, _ = lqr_law(
        one, one, k[None, None], 1e-9, e_d, e_l, e_theta, 0.0, 0.0, 0.0, v_d, omega_d, 0.0, 0.0
    )
    assert v_r == pytest.approx(v_d * math.cos(e_theta) - k[0] @ s, abs=1e-12)
    assert omega_r == pytest.approx(omega_d - k[1] @ s, abs=1e-12)
