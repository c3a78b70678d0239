"""The LTV MPC (control/mpc.py): ZOH matrices, LQR limit, bounds, fallbacks, determinism, loop."""

from __future__ import annotations

import math
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from neurotrack.control.lqr import error_matrices, lqr_gain
from neurotrack.control.mpc import Mpc, MpcSettings, newton_kleinman, terminal_cost, zoh_matrices
from neurotrack.control.protocol import Command, Controller, Estimate, ReferenceState
from neurotrack.errors import InputError
from neurotrack.reference import reference_from_config, reference_state
from neurotrack.scenario import load_scenario

Q = np.array([4.0, 6.25, 1.0])
R = np.array([1.0, 1.0])
LOOSE = {
    "v_min": -math.inf,
    "v_max": math.inf,
    "omega_max": math.inf,
    "accel_max": math.inf,
    "angular_accel_max": math.inf,
}


def stand_in(preset: str, settings: MpcSettings = MpcSettings()) -> SimpleNamespace:
    """A scenario as Mpc.reset reads it: the preset's reference, the MPC's controller keys.

    Stands in for the schema's ``[controller]`` / ``[controller.mpc]`` keys until they land.
    """
    mpc = SimpleNamespace(
        horizon=settings.horizon,
        step=settings.step,
        q=list(settings.q),
        r=list(settings.r),
        eps_abs=settings.eps,
        max_iter=settings.max_iter,
    )
    controller = SimpleNamespace(
        kind="mpc",
        v_min=settings.v_min,
        v_max=settings.v_max,
        omega_max=settings.omega_max,
        accel_max=settings.accel_max,
        angular_accel_max=settings.angular_accel_max,
        mpc=mpc,
    )
    sc = load_scenario(preset)
    return SimpleNamespace(reference=sc.reference, initial=sc.initial, controller=controller)


def pose_with_error(ref_state, e):
    """The robot pose whose error (33) to ``ref_state`` is e = [e_D, e_L, e_θ]."""
    e_d, e_l, e_theta = e
    theta = ref_state[2] - e_theta
    c, s = math.cos(theta), math.sin(theta)
    return ref_state[0] - (c * e_d - s * e_l), ref_state[1] - (s * e_d + c * e_l), theta


# --------------------------------------------------------------------------- ZOH matrices


@given(
    st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=8),
    st.sampled_from([0.0, 1e-12, -3e-7, 1e-5, 2e-3, -0.3, 0.66, 2.5, -7.0]),
    st.sampled_from([0.01, 0.05, 0.2]),
)
def test_zoh_matrices_are_the_matrix_exponential(v, omega_scale, step):
    v = np.array(v)
    omega = omega_scale * (1.0 + 0.1 * np.arange(v.size))
    a_d, b_d = zoh_matrices(v, omega, step)
    assert a_d.shape == (v.size, 3, 3) and b_d.shape == (v.size, 3, 2)
    for i in range(v.size):
        a, b = error_matrices(v[i], omega[i])
        augmented = np.zeros((5, 5))
        augmented[:3, :3], augmented[:3, 3:] = a, b
        exact = scipy.linalg.expm(augmented * step)
        np.testing.assert_allclose(a_d[i], exact[:3, :3], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(b_d[i], exact[:3, 3:], rtol=0.0, atol=1e-12)


def test_zoh_matrices_are_continuous_across_the_series_switch():
    # Either side of |ωT| = 1e-3, where B_d[0, 1] switches from closed form to series.
    step = 0.05
    omega = np.array([0.999e-3, 1.001e-3]) / step
    _, b_d = zoh_matrices(np.array([0.5, 0.5]), omega, step)
    slope = (b_d[1, 0, 1] - b_d[0, 0, 1]) / (omega[1] - omega[0])
    # B_d[0, 1] = −vT³ω/6 + O(ω³): its slope in ω is −vT³/6.
    assert slope == pytest.approx(-0.5 * step**3 / 6.0, rel=1e-5)


# --------------------------------------------------------------------------- terminal cost


@given(st.floats(0.05, 1.5), st.floats(-2.5, 2.5), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1))
def test_terminal_cost_newton_kleinman_equals_scipy(v_d, omega_d, dv, dw):
    start = terminal_cost(v_d, omega_d, Q, R)  # scipy's solve_continuous_are
    a, b = error_matrices(v_d, omega_d)
    np.testing.assert_allclose(
        start, scipy.linalg.solve_continuous_are(a, b, np.diag(Q), np.diag(R)), atol=1e-14
    )
    refined = terminal_cost(v_d + dv, omega_d + dw, Q, R, start=start)
    v_eff = max(v_d + dv, 0.05)
    a, b = error_matrices(v_eff, omega_d + dw)
    exact = scipy.linalg.solve_continuous_are(a, b, np.diag(Q), np.diag(R))
    np.testing.assert_allclose(refined, exact, rtol=1e-11, atol=1e-11)


def test_newton_kleinman_refuses_a_start_that_does_not_stabilise():
    a, b = error_matrices(-0.5, 0.2)  # reversing: the forward gain destabilises it
    forward = terminal_cost(0.5, 0.2, Q, R)
    _, ok = newton_kleinman(a, b, Q, R, forward, 8)
    assert not ok
    # terminal_cost then falls back on scipy and still returns the stabilising solution.
    x = terminal_cost(-0.5, 0.2, Q, R, start=forward)
    k = (b.T @ x) / R[:, None]
    assert np.max(np.linalg.eigvals(a - b @ k).real) < 0.0


# --------------------------------------------------------------------------- settings


def test_settings_from_the_scenario_keys():
    chosen = MpcSettings(
        horizon=12, step=0.1, q=(1.0, 2.0, 3.0), r=(0.5, 0.25), v_min=-0.2, v_max=0.8,
        omega_max=1.5, accel_max=1.0, angular_accel_max=2.0, eps=1e-5, max_iter=100,
    )  # fmt: skip
    assert MpcSettings.from_scenario(stand_in("report", chosen)) == chosen
    assert MpcSettings() == MpcSettings(
        horizon=30, step=0.05, q=(4, 6.25, 1), r=(1, 1), v_min=0.0, v_max=1.0,
        omega_max=2.5, accel_max=2.5, angular_accel_max=3.2, eps=1e-4, max_iter=4000,
    )  # fmt: skip


@pytest.mark.parametrize(
    "bad",
    [
        {"horizon": 0},
        {"step": 0.0},
        {"q": (1.0, -1.0, 1.0)},
        {"r": (1.0, 0.0)},
        {"q": (1.0, 1.0)},
        {"v_min": 1.0, "v_max": 0.5},
        {"omega_max": -1.0},
        {"accel_max": math.nan},
        {"eps": 0.0},
        {"max_iter": 0},
    ],
)
def test_bad_settings_are_an_input_error(bad):
    with pytest.raises(InputError, match="mpc settings"):
        MpcSettings(**bad)


def test_missing_osqp_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "osqp", None)  # `import osqp` now raises ImportError
    with pytest.raises(InputError, match=r"pip install neurotrack\[mpc\]"):
        Mpc().reset(stand_in("report"))


def test_is_a_controller_and_needs_a_reset():
    controller = Mpc()
    assert isinstance(controller, Controller)
    with pytest.raises(RuntimeError, match="reset"):
        controller.command(0.0, Estimate(0, 0, 0, 0, 0), ReferenceState(0, 0, 0, 0, 0, 0, 0))


# --------------------------------------------------------------------------- LQR limit


def first_move_gain(preset: str, step: float, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """−∂δ_0/∂e_0 of the unconstrained MPC at t = 0, and the LQR gain at the same Q, R."""
    settings = MpcSettings(horizon=horizon, step=step, eps=1e-10, max_iter=100_000, **LOOSE)
    scenario = stand_in(preset, settings)
    r0 = reference_state(reference_from_config(scenario.reference), 0.0)
    h = 0.01  # the QP is linear in e_0 (no bound active), so any size gives the same ratio
    gain = np.empty((2, 3))
    for j in range(3):
        controller = Mpc()
        controller.reset(scenario)
        e = np.zeros(3)
        e[j] = h
        cmd = controller.command(0.0, Estimate(*pose_with_error(r0, e), 0, 0), ReferenceState(*r0))
        assert controller.stats["fallbacks"] == 0
        gain[:, j] = -np.array([cmd.v - r0[3], cmd.omega - r0[4]]) / h
    return gain, lqr_gain(r0[3], r0[4], Q, R)[0]


@pytest.mark.parametrize("preset", ["report", "line"])
def test_unconstrained_first_move_is_the_lqr_law_to_first_order_in_the_step(preset):
    # Horizon 10 s, far longer than the closed loop's time constants (≈ 1 s): the MPC is
    # then the discrete LQR of the ZOH model with the cost sampled at T_m, whose gain
    # differs from the continuous one by O(T_m). Measured: max |ΔK| = 0.110 (circle) and
    # 0.114 (line) at T_m = 0.05 s, half that at 0.025 s.
    gain, lqr = first_move_gain(preset, 0.05, 200)
    half, _ = first_move_gain(preset, 0.025, 400)
    gap, gap_half = np.max(np.abs(gain - lqr)), np.max(np.abs(half - lqr))
    assert gap <= 3.0 * 0.05
    assert 0.4 <= gap_half / gap <= 0.6  # first order in T_m


# --------------------------------------------------------------------------- bounds

BOUNDED = MpcSettings(v_min=0.0, v_max=1.0, omega_max=1.2, accel_max=1.0, angular_accel_max=2.0)

reference_states = st.tuples(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi),
    st.floats(-0.5, 1.5), st.floats(-3, 3), st.floats(-2, 2), st.floats(-2, 2),
)  # fmt: skip
estimates = st.tuples(
    st.floats(-4, 4), st.floats(-4, 4), st.floats(-math.pi, math.pi),
    st.floats(-1, 2), st.floats(-3, 3),
)  # fmt: skip


def assert_within(cmd: Command, s: MpcSettings, prev: tuple[float, float], elapsed: float):
    assert all(math.isfinite(c) for c in cmd)
    assert s.v_min <= cmd.v <= s.v_max
    assert -s.omega_max <= cmd.omega <= s.omega_max
    # The rate bounds are met exactly up to one rounding of the difference.
    assert abs(cmd.v - prev[0]) <= s.accel_max * elapsed + 1e-15
    assert abs(cmd.omega - prev[1]) <= s.angular_accel_max * elapsed + 1e-15
    assert abs(cmd.v_dot) <= s.accel_max
    assert abs(cmd.omega_dot) <= s.angular_accel_max
    # The ramp the loop may hold (v_r + v̇_r·s) stays in the box over one stage.
    assert s.v_min - 1e-15 <= cmd.v + cmd.v_dot * s.step <= s.v_max + 1e-15
    assert abs(cmd.omega + cmd.omega_dot * s.step) <= s.omega_max + 1e-15


@given(
    st.sampled_from(["report", "figure8", "line"]),
    st.floats(0.0, 20.0),
    st.lists(st.tuples(estimates, reference_states), min_size=1, max_size=4),
    st.sampled_from([0.0, 0.01, 0.05, 0.1, 0.123]),
)
def test_commands_never_exceed_the_bounds(preset, t0, calls, elapsed):
    controller = Mpc(BOUNDED)
    controller.reset(stand_in(preset))
    s = BOUNDED
    t = t0
    for k, (est, ref) in enumerate(calls):
        if k == 0:
            # The first command is bounded against the estimated twist, clipped to the box,
            # over one stage.
            prev = (min(max(est[3], s.v_min), s.v_max), min(max(est[4], -s.omega_max), s.omega_max))
            dt = s.step
        else:
            # The bound is over the time between the calls as the floats give it.
            t_prev, t = t, t + elapsed
            dt = t - t_prev
        cmd = controller.command(t, Estimate(*est), ReferenceState(*ref))
        assert_within(cmd, s, prev, dt)
        prev = (cmd.v, cmd.omega)


def test_failed_solves_fall_back_on_the_previous_plan_within_the_bounds():
    # One ADMM iteration cannot meet eps = 1e-10: every call is a fallback. The first one
    # has no plan yet (δ = 0: the reference twist, projected onto the bounds).
    settings = MpcSettings(eps=1e-10, max_iter=1, v_max=0.4, accel_max=1.0)
    controller = Mpc(settings)
    controller.reset(stand_in("report", settings))
    ref = reference_from_config(stand_in("report").reference)
    r0 = reference_state(ref, 0.0)
    cmd = controller.command(0.0, Estimate(1.5, -0.5, 0.0, 0.0, 0.0), ReferenceState(*r0))
    assert controller.stats["fallbacks"] == 1 and controller.stats["solves"] == 1
    assert cmd.v == min(0.4, settings.accel_max * 0.05)  # the robot is at rest
    assert cmd.omega == min(r0[4], settings.angular_accel_max * 0.05)
    prev = (cmd.v, cmd.omega)
    for k in range(1, 6):
        t = 0.05 * k
        r = reference_state(ref, t)
        est = Estimate(math.nan, -0.5, 0.0, 0.0, 0.0) if k == 3 else Estimate(1.5, -0.5, 0, 0, 0)
        cmd = controller.command(t, est, ReferenceState(*r))
        assert_within(cmd, settings, prev, 0.05)
        prev = (cmd.v, cmd.omega)
    # The non-finite estimate is not sent to OSQP.
    assert controller.stats["fallbacks"] == 6 and controller.stats["solves"] == 5


# --------------------------------------------------------------------------- closed loop

DT = 0.01
EVERY = 5  # the controller runs at 20 Hz, one MPC stage


def unicycle_run(controller: Mpc, preset: str, duration: float):
    """Noise-free kinematic unicycle under the MPC: (times, position errors, commands).

    x' = v cos θ, y' = v sin θ, θ' = ω with (v, ω) = (v_r, ω_r) held between updates; each
    step is integrated exactly (an arc), so the only error source is the controller.
    """
    scenario = stand_in(preset)
    controller.reset(scenario)
    ref = reference_from_config(scenario.reference)
    x, y, theta = scenario.initial.pose
    v = omega = 0.0
    n = round(duration / DT)
    errors = np.empty(n + 1)
    commands = []
    for k in range(n + 1):
        t = k * DT
        r = reference_state(ref, t)
        errors[k] = math.hypot(r[0] - x, r[1] - y)
        if k % EVERY == 0:
            cmd = controller.command(t, Estimate(x, y, theta, v, omega), ReferenceState(*r))
            commands.append(cmd)
            v, omega = cmd.v, cmd.omega
        half = 0.5 * omega * DT
        chord = v * DT * (math.sin(half) / half if half != 0.0 else 1.0)
        x += chord * math.cos(theta + half)
        y += chord * math.sin(theta + half)
        theta = math.remainder(theta + omega * DT, 2.0 * math.pi)
    return np.arange(n + 1) * DT, errors, commands


@pytest.mark.parametrize(
    ("preset", "duration", "after", "bound"),
    [
        # Measured maxima of |p_d − p| after `after` s, bounds ×2: circle 0.59 mm; line
        # (1 m off, turned 0.5 rad away) 0.80 mm; figure 8 over one period 2.5 mm (the
        # command is held over 0.05 s while v_d, ω_d change: a residual of O(T·v̇_d)).
        ("report", 12.0, 6.0, 1.2e-3),
        ("line", 12.0, 8.0, 1.6e-3),
        ("figure8", 30.0, 6.0, 5.0e-3),
    ],
)
def test_converges_from_an_offset_start(preset, duration, after, bound):
    controller = Mpc()
    t, errors, commands = unicycle_run(controller, preset, duration)
    assert errors[0] > 0.5
    assert np.max(errors[t >= after]) < bound
    assert controller.stats["fallbacks"] == 0
    s = MpcSettings()
    for k, cmd in enumerate(commands):
        prev = (0.0, 0.0) if k == 0 else (commands[k - 1].v, commands[k - 1].omega)
        assert_within(cmd, s, prev, s.step)


def test_same_calls_give_the_same_commands_bit_for_bit():
    first, second = Mpc(), Mpc()
    _, errors_1, commands_1 = unicycle_run(first, "figure8", 6.0)
    _, errors_2, commands_2 = unicycle_run(second, "figure8", 6.0)
    assert commands_1 == commands_2  # exact float equality, element by element
    assert np.array_equal(errors_1, errors_2)
    assert first.stats["iterations"] == second.stats["iterations"]
    # reset() forgets the previous run: the same controller repeats it.
    _, _, commands_3 = unicycle_run(first, "figure8", 6.0)
    assert commands_3 == commands_1
