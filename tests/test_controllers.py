"""The controllers in the closed loop: LQR, Python controllers, the control rate, the actuator.

Kernel-level properties are in test_lqr.py, test_actuators.py, test_pure_pursuit.py and
test_mpc.py; here each is checked in the compiled loop against a closed form or against
another run.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.scenario import ScenarioError
from neurotrack.simulate import SimulationError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
IDEAL = {"estimator.kind": "oracle", "noise.enabled": False}
STATE = ("x", "y", "theta", "v", "omega", "v_cmd", "omega_cmd", "tau_r", "tau_l", "x_hat")


def _example_controller():
    spec = importlib.util.spec_from_file_location(
        "python_controller", EXAMPLES / "python_controller.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Conventional


def _scenario(preset="report", **overrides):
    return load_scenario(preset, overrides=overrides)


@pytest.mark.parametrize("rate", [None, 20.0])
def test_python_conventional_law_gives_the_compiled_run(rate):
    """The example's law in plain Python equals the compiled (45, 46) run, filters and noise on."""
    over = {"controller.kind": "conventional", "sim.duration": 10.0}
    if rate is not None:
        over["controller.rate"] = rate
    compiled = simulate(_scenario(**over))
    python = simulate(_scenario(**over), controller=_example_controller()())
    for col in STATE + ("nees", "z_x", "cmd_update"):
        np.testing.assert_allclose(python[col], compiled[col], rtol=0, atol=1e-9, err_msg=col)


def test_python_controller_by_spec_equals_the_object(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    over = {"controller.kind": "python", "controller.spec": "python_controller:Conventional"}
    sc = _scenario(**over, **{"sim.duration": 3.0})
    by_spec = simulate(sc)
    by_object = simulate(sc, controller=_example_controller()())
    assert np.array_equal(by_spec.data, by_object.data, equal_nan=True)
    batch = simulate_batch(sc, seeds=[0, 5])
    single = simulate(_scenario(**over, **{"sim.duration": 3.0, "sim.seed": 5}))
    assert np.array_equal(
        batch.metrics[1], np.array(list(single.metrics().values()), float), equal_nan=True
    )


def test_bad_python_spec_is_one_clear_error(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from neurotrack.errors import InputError

    for spec, words in (
        ("no_such_module:X", "cannot import"),
        ("python_controller:Nope", "has no"),
    ):
        with pytest.raises(InputError, match=words):
            simulate(_scenario(**{"controller.kind": "python", "controller.spec": spec}))


def test_a_python_controller_is_refused_by_the_kinematic_loop():
    from neurotrack.errors import InputError

    sc = _scenario(**IDEAL, **{"sim.mode": "kinematic", "controller.kind": "conventional"})
    with pytest.raises(InputError, match="dynamic loop"):
        simulate(sc, controller=_example_controller()())


def test_a_non_finite_command_stops_the_run():
    class Broken:
        def reset(self, scenario):
            pass

        def command(self, t, estimate, reference):
            return (math.nan, 0.0, 0.0, 0.0)

    with pytest.raises(SimulationError, match="four finite numbers"):
        simulate(_scenario(**{"sim.duration": 1.0}), controller=Broken())


def test_rate_of_every_step_is_the_unrated_run():
    base = simulate(_scenario(**{"sim.duration": 5.0}))
    rated = simulate(_scenario(**{"sim.duration": 5.0, "controller.rate": 100.0}))
    assert np.array_equal(base.data, rated.data, equal_nan=True)


@pytest.mark.parametrize("kind", ["bioinspired", "lqr"])
def test_ramp_hold_moves_the_command_on_at_its_rate(kind):
    r = simulate(
        _scenario(**{"controller.kind": kind, "controller.rate": 10.0, "sim.duration": 4.0})
    )
    k = np.arange(r.t.size)
    update = r["cmd_update"] == 1.0
    assert np.array_equal(update, k % 10 == 0)
    last = np.maximum.accumulate(np.where(update, k, 0))
    for cmd, rate in (("v_cmd", "v_cmd_dot"), ("omega_cmd", "omega_cmd_dot")):
        ramp = r[cmd][last] + r[rate][last] * (r.t - r.t[last])
        np.testing.assert_allclose(r[cmd], ramp, rtol=0, atol=1e-12)
        assert np.array_equal(r[rate], r[rate][last])


def test_zero_hold_keeps_the_command_and_reads_no_rate():
    r = simulate(
        _scenario(**{"controller.rate": 20.0, "controller.hold": "zero", "sim.duration": 3.0})
    )
    k = np.arange(r.t.size)
    last = k - k % 5
    held = k % 5 != 0
    assert np.array_equal(r["v_cmd"], r["v_cmd"][last])
    assert np.all(r["v_cmd_dot"][held] == 0.0) and np.all(r["omega_cmd_dot"][held] == 0.0)


def test_a_rate_that_is_not_a_whole_number_of_steps_is_refused():
    with pytest.raises(ScenarioError, match=r"controller\.rate"):
        _scenario(**{"controller.rate": 30.0})


@pytest.mark.parametrize("kind", ["lqr", "pure_pursuit", "mpc"])
def test_the_kinematic_loop_takes_only_the_stateless_laws(kind):
    with pytest.raises(ScenarioError, match=r"controller\.kind"):
        _scenario(**{**IDEAL, "sim.mode": "kinematic", "controller.kind": kind})


def test_actuator_delay_shifts_the_clipped_command_by_exactly_its_steps():
    over = {"robot.torque_limit": 3.0, "actuator.delay": 0.03, "sim.duration": 3.0}
    r = simulate(_scenario(**over))
    for wheel in ("r", "l"):
        applied, cmd = r[f"tau_{wheel}"], r[f"tau_{wheel}_cmd"]
        assert np.all(applied[:3] == 0.0)
        assert np.array_equal(applied[3:], np.clip(cmd[:-3], -3.0, 3.0)[: applied.size - 3])


def test_actuator_dead_band_and_gain_are_the_closed_form():
    r = simulate(
        _scenario(**{"actuator.dead_band": 0.2, "actuator.gain": 0.9, "sim.duration": 3.0})
    )
    for wheel in ("r", "l"):
        u = r[f"tau_{wheel}_cmd"]
        expected = np.where(np.abs(u) <= 0.2, 0.0, 0.9 * (u - 0.2 * np.sign(u)))
        np.testing.assert_allclose(r[f"tau_{wheel}"], expected, rtol=1e-15, atol=0)
    assert np.all(r["saturated"] == 0.0)


def test_saturated_marks_the_steps_the_limit_cut():
    r = simulate(_scenario(**{"robot.torque_limit": 8.0, "sim.duration": 3.0}))
    cut = (np.abs(r["tau_r_cmd"]) > 8.0) | (np.abs(r["tau_l_cmd"]) > 8.0)
    assert cut.any() and not cut.all()
    assert np.array_equal(r["saturated"] == 1.0, cut)


def test_the_speed_envelope_stops_the_wheels_at_their_no_load_speed():
    """Full forward torque on a straight line: v never passes r·φ̇₀."""
    over = {
        "reference.kind": "line",
        "reference.speed": 3.0,
        "robot.torque_limit": 4.0,
        "actuator.wheel_speed_limit": 1.5,
        "sim.duration": 20.0,
        **IDEAL,
    }
    r = simulate(_scenario(**over))
    assert r["v"].max() <= 1.5 * 1.0 + 1e-9
    assert r["v"][-1] > 0.95 * 1.5


# Each reference's preset, with its own offset start (0.71, 1.0 and 0.71 m off).
PRESET = {"circle": "report", "line": "line", "figure8": "figure8"}
# Position error bounds after 10 s, m: twice the measured maximum (LQR 1.9e-5, 9.4e-5,
# 1.9e-4; pure pursuit 2.4e-4, 1.3e-3, 8.2e-2; MPC at 20 Hz 1.2e-5, 1.1e-4, 8.6e-5). Pure
# pursuit cuts the figure-8's tight ends (radius of curvature 0.5 m): its error there stays
# near 0.08 m.
BOUND = {
    "lqr": {"circle": 4e-5, "line": 2e-4, "figure8": 4e-4},
    "pure_pursuit": {"circle": 5e-4, "line": 3e-3, "figure8": 0.17},
    "mpc": {"circle": 3e-5, "line": 2.2e-4, "figure8": 1.8e-4},
}


@pytest.mark.parametrize("kind", ["lqr", "pure_pursuit", "mpc"])
@pytest.mark.parametrize("reference", ["circle", "line", "figure8"])
def test_laws_converge_to_a_noise_free_reference(kind, reference):
    over = {"controller.kind": kind, "sim.duration": 20.0}
    if kind == "mpc":
        over["controller.rate"] = 20.0
    r = simulate(_scenario(PRESET[reference], **IDEAL, **over))
    e = np.hypot(r["e_d"], r["e_l"])
    assert e[0] > 0.5
    assert e[r.t >= 10.0].max() < BOUND[kind][reference]


def test_lqr_command_rate_is_the_derivative_of_its_command():
    """Oracle, no noise: the analytic v̇_r, ω̇_r equal central differences of v_r, ω_r."""
    r = simulate(
        _scenario(
            **IDEAL,
            **{
                "controller.kind": "lqr",
                "reference.kind": "figure8",
                "sim.dt": 1e-3,
                "sim.duration": 6.0,
            },
        )
    )
    dt = 1e-3
    for cmd, rate in (("v_cmd", "v_cmd_dot"), ("omega_cmd", "omega_cmd_dot")):
        diff = (r[cmd][2:] - r[cmd][:-2]) / (2 * dt)
        mid = r[rate][1:-1]
        scale = np.abs(mid).max()
        assert np.median(np.abs(diff - mid)) < 1e-4 * scale
        assert np.abs(diff - mid)[100:].max() < 2e-2 * scale


@pytest.mark.parametrize("rate", [None, 20.0])
def test_pure_pursuit_never_exceeds_its_bounds(rate):
    over = {
        "controller.kind": "pure_pursuit",
        "reference.kind": "figure8",
        "sim.duration": 20.0,
        "noise.enabled": True,
        "controller.v_max": 0.6,
        "controller.omega_max": 1.2,
    }
    if rate is not None:
        over["controller.rate"] = rate
    r = simulate(_scenario("noisy", **over))
    assert r["v_cmd"].min() >= 0.0
    assert r["v_cmd"].max() <= 0.6
    assert np.abs(r["omega_cmd"]).max() <= 1.2
    assert r["v_cmd"].max() > 0.5  # the bound is reached, so the check means something


def test_mpc_never_exceeds_its_bounds_in_the_loop():
    """Noisy sensing, 20 Hz, ramp hold: the command stays in its box at every step, and its
    rate within the rate bounds."""
    over = {
        "controller.kind": "mpc",
        "controller.rate": 20.0,
        "reference.kind": "figure8",
        "sim.duration": 15.0,
        "controller.v_max": 0.6,
        "controller.omega_max": 1.2,
        "controller.accel_max": 1.0,
        "controller.angular_accel_max": 2.0,
    }
    r = simulate(_scenario("noisy", **over))
    tol = 1e-12
    assert r["v_cmd"].min() >= -tol and r["v_cmd"].max() <= 0.6 + tol
    assert np.abs(r["omega_cmd"]).max() <= 1.2 + tol
    assert np.abs(r["v_cmd_dot"]).max() <= 1.0 + tol
    assert np.abs(r["omega_cmd_dot"]).max() <= 2.0 + tol
    assert r["v_cmd"].max() > 0.55 and np.abs(r["v_cmd_dot"]).max() > 0.9
