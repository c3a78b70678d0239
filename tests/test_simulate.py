"""The closed loop: convergence, Lyapunov decrease, error dynamics, velocity jump, determinism;
the scenario validated again before a run."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.control.tracking_error import error_rates, tracking_error
from neurotrack.errors import InputError
from neurotrack.scenario import ScenarioError, StabilityWarning, scenario_to_toml

IDEAL = {"estimator.kind": "oracle", "noise.enabled": False}


def _run(preset="report", **overrides):
    """A run of the ideal loop: the controller reads the true state, no noise."""
    return simulate(load_scenario(preset, overrides={**IDEAL, **overrides}))


@pytest.mark.parametrize("controller", ["bioinspired", "conventional"])
@pytest.mark.parametrize("reference", ["circle", "figure8", "line"])
def test_noise_free_runs_converge(reference, controller):
    r = _run(**{"reference.kind": reference, "controller.kind": controller, "sim.duration": 40.0})
    m = r.metrics()
    assert m["final_position_error"] < 1e-3
    assert abs(r["e_theta"][-1]) < 1e-3
    for col in ("x", "y", "theta", "v", "omega", "v_cmd", "omega_cmd", "tau_r", "tau_l"):
        assert np.isfinite(r[col]).all()


def test_velocity_errors_decay_at_c4_and_c5():
    """On the ideal plant e_v(t) = e_v(0) e^{-C4 t} and e_ω(t) = e_ω(0) e^{-C5 t} (55, 56);
    the torque is held over each step, so this holds to O(dt)."""
    r = _run(**{"sim.dt": 1e-3, "sim.duration": 1.0, "initial.twist": [0.8, -0.6]})
    t = r.t
    for cmd, meas, gain in (("v_cmd", "v", 5.0), ("omega_cmd", "omega", 5.0)):
        e = r[cmd] - r[meas]
        assert abs(e[0]) > 0.1
        np.testing.assert_allclose(e, e[0] * np.exp(-gain * t), atol=0.01 * abs(e[0]))


def test_error_transform_and_dynamics_match_finite_differences():
    r = _run(**{"sim.dt": 1e-3, "sim.duration": 6.0})
    # (33) from the logged poses, by an independent formula.
    th = r["theta"]
    ex, ey = r["x_ref"] - r["x"], r["y_ref"] - r["y"]
    np.testing.assert_allclose(r["e_d"], np.cos(th) * ex + np.sin(th) * ey, atol=1e-12)
    np.testing.assert_allclose(r["e_l"], -np.sin(th) * ex + np.cos(th) * ey, atol=1e-12)
    # (34) against central differences of the simulated errors.
    dt = r.scenario.sim.dt
    rates = np.array(
        [
            error_rates(a, b, c, v, w, vd, wd)
            for a, b, c, v, w, vd, wd in zip(
                r["e_d"], r["e_l"], r["e_theta"], r["v"], r["omega"], r["v_ref"], r["omega_ref"]
            )
        ]
    )
    for j, col in enumerate(("e_d", "e_l", "e_theta")):
        fd = np.gradient(np.unwrap(r[col]) if col == "e_theta" else r[col], dt)
        np.testing.assert_allclose(rates[2:-2, j], fd[2:-2], atol=2e-4)
    # The logged command rates are the derivative of the logged commands.
    for cmd in ("v_cmd", "omega_cmd"):
        fd = np.gradient(r[cmd], dt)
        np.testing.assert_allclose(r[cmd + "_dot"][2:-2], fd[2:-2], atol=5e-3)


initial = st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.1, 3.1))


@given(
    initial,
    st.sampled_from(["bioinspired", "conventional"]),
    st.sampled_from(["circle", "figure8", "line", "sinusoid"]),
)
def test_kinematic_lyapunov_non_increasing(pose, controller, reference):
    r = _run(
        **{
            "sim.mode": "kinematic",
            "controller.kind": controller,
            "reference.kind": reference,
            "initial.pose": list(pose),
            "sim.duration": 15.0,
        }
    )
    v1 = r["V1"]
    assert np.all(np.diff(v1) <= 1e-9 * (1.0 + v1[:-1]))
    assert v1[-1] < v1[0] or v1[0] < 1e-12


@given(initial, st.sampled_from(["kinematic", "dynamic"]), st.floats(0.5, 8.0))
def test_neuron_stays_in_bounds(pose, mode, bound):
    r = _run(
        **{
            "sim.mode": mode,
            "initial.pose": list(pose),
            "controller.b1": bound,
            "controller.d1": bound,
            "sim.duration": 10.0,
        }
    )
    assert r["v_s"].min() >= -bound - 1e-9
    assert r["v_s"].max() <= bound + 1e-9


def test_kinematic_rk4_converges_at_order_four():
    def final(dt):
        r = _run(
            **{
                "sim.mode": "kinematic",
                "controller.kind": "conventional",
                "sim.dt": dt,
                "sim.duration": 4.0,
                "sensors.pose_rate": None,
            }
        )
        return np.array([r["x"][-1], r["y"][-1], r["theta"][-1]])

    a, b, c = final(0.04), final(0.02), final(0.01)
    order = math.log2(np.linalg.norm(a - b) / np.linalg.norm(b - c))
    assert order == pytest.approx(4.0, abs=0.3)


def test_bioinspired_removes_the_start_up_jump():
    bio = _run("velocity_jump").metrics()
    conv = _run("velocity_jump", **{"controller.kind": "conventional"}).metrics()
    assert conv["velocity_jump"] > 1.0
    assert bio["velocity_jump"] <= 0.2 * conv["velocity_jump"]
    assert bio["peak_v_cmd"] < conv["peak_v_cmd"]
    assert bio["final_position_error"] < 1e-3 and conv["final_position_error"] < 1e-3


@pytest.mark.parametrize("estimator", ["ukf", "ekf", "oracle"])
def test_same_seed_same_result_bit_for_bit(estimator):
    """The full noisy loop: same seed, same bits; another seed, other noise."""

    def run(seed):
        return simulate(
            load_scenario(
                "report",
                overrides={
                    "sim.seed": seed,
                    "sim.duration": 5.0,
                    "estimator.kind": estimator,
                    "sensors.pose_dropout": 0.2,
                    "sensors.pose_outlier_probability": 0.1,
                },
            )
        )

    a, b, c = run(7), run(7), run(8)
    assert a.data.tobytes() == b.data.tobytes()
    assert not np.array_equal(a["x"], c["x"])


def test_torque_limit_is_respected():
    r = _run(**{"robot.torque_limit": 2.0, "sim.duration": 10.0})
    assert np.abs(r["tau_r"]).max() <= 2.0 and np.abs(r["tau_l"]).max() <= 2.0
    assert r.metrics()["peak_torque"] == 2.0


def test_logged_errors_are_the_controllers_view():
    """With the oracle estimator the controller's error is the true error (33)."""
    r = _run(**{"sim.duration": 2.0})
    e = np.array(
        [
            tracking_error(x, y, th, xr, yr, thr)
            for x, y, th, xr, yr, thr in zip(
                r["x"], r["y"], r["theta"], r["x_ref"], r["y_ref"], r["theta_ref"]
            )
        ]
    )
    np.testing.assert_array_equal(
        e, r.data[:, [r.columns.index(c) for c in ("e_d", "e_l", "e_theta")]]
    )


def _changed(scenario, section: str, **values):
    """``scenario`` with ``section``'s fields replaced, as model_copy does: no validation."""
    part = getattr(scenario, section).model_copy(update=values)
    return scenario.model_copy(update={section: part})


@pytest.mark.parametrize(
    "section, values, key",
    [
        ("robot", {"mass": -1.0}, "robot.mass"),
        ("robot", {"wheel_radius": float("nan")}, "robot.wheel_radius"),
        ("sim", {"dt": "0.01"}, "sim.dt"),
        ("sim", {"seed": -1}, "sim.seed"),
        ("controller", {"kind": "fuzzy"}, "controller.kind"),
    ],
)
def test_a_scenario_changed_after_validation_is_refused_as_its_file_would_be(
    tmp_path, section, values, key
):
    bad = _changed(load_scenario("report", overrides={"sim.duration": 1.0}), section, **values)
    path = tmp_path / "bad.toml"
    path.write_text(scenario_to_toml(bad), encoding="utf-8")
    with pytest.raises(ScenarioError) as from_file:
        load_scenario(path)
    for call in (lambda: simulate(bad), lambda: simulate_batch(bad, n_runs=2)):
        with pytest.raises(ScenarioError) as info:
            call()
        first, *problems = str(info.value).splitlines()
        assert first.startswith(("simulate: scenario 'report'", "simulate_batch: scenario"))
        assert any(line.strip().startswith(f"{key}:") for line in problems)
        # The same problems, word for word, as the file of the same contents.
        assert problems == str(from_file.value).splitlines()[1:]


def test_validating_again_neither_warns_again_nor_changes_the_run():
    with pytest.warns(StabilityWarning):
        scenario = load_scenario("report", overrides={"sim.duration": 1.0, "controller.b1": 0.5})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = simulate(scenario)
    assert caught == []
    assert result.scenario == scenario
    # A valid copy made with model_copy runs as the scenario it equals.
    copy = _changed(scenario, "robot", mass=scenario.robot.mass)
    assert simulate(copy).data.tobytes() == result.data.tobytes()


def test_something_else_than_a_scenario_is_refused():
    with pytest.raises(InputError, match="simulate: scenario must be a neurotrack.Scenario"):
        simulate("report")
