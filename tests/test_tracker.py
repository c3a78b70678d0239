"""The step API: a Tracker driven with a simulated run's readings is that run's computer.

The oracle is the simulated run itself (``neurotrack.simulate``): its log holds the readings
that reached the filters at each step (NaN where none came), the estimate the controller read
and the command it gave.  A Tracker fed those readings step by step must give the same
estimates and commands, bit for bit.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from neurotrack import load_scenario, simulate
from neurotrack.errors import InputError
from neurotrack.layout import (
    C_REJ,
    C_REP,
    C_THH,
    C_TL,
    C_TLC,
    C_TR,
    C_TRC,
    C_UPD,
    C_VC,
    C_VCD,
    C_VH,
    C_WC,
    C_WCD,
    C_WH,
    C_XH,
    C_YH,
    C_ZTH,
    C_ZV,
    C_ZW,
    C_ZX,
    C_ZY,
)
from neurotrack.loop import initial_estimate
from neurotrack.lowering import kernel_inputs, reference_draws
from neurotrack.model import saturate_torques
from neurotrack.tracker import Tracker

SHORT = {"sim.duration": 3.0}

CASES = {
    "report": ("report", {}),
    "rate": ("report", {"controller.rate": 20.0}),
    "ekf": ("report", {"estimator.kind": "ekf"}),
    "ekf_rate_zero_hold": (
        "report",
        {"estimator.kind": "ekf", "controller.rate": 25.0, "controller.hold": "zero"},
    ),
    # Fed at their arrival as current: the loop must fuse them so too (refilter: test_timing).
    "faults": ("faults", {"estimator.lag_handling": "ignore"}),
    "kf_drag": (
        "report",
        {
            "estimator.kf_drag": [[0.1, 0.02], [0.0, 0.2]],
            "estimator.kf_caster_friction": [0.00133, 0.0601],
            "estimator.kf_caster_arm": 1.5,
            "estimator.kf_turn_drag": 0.0093,
        },
    ),
    "conventional_limit": (
        "report",
        {"controller.kind": "conventional", "robot.torque_limit": 0.5},
    ),
    "pure_pursuit": ("report", {"controller.kind": "pure_pursuit", "controller.rate": 20.0}),
    "lqr": ("figure8", {"controller.kind": "lqr"}),
    "no_kf_latency": (
        "report",
        {"estimator.velocity_filter": "none", "sensors.pose_latency": 3},
    ),
    "actuated": ("actuated", {}),
    "arc_trapezoid": ("report", {"estimator.motion_model": "arc_trapezoid"}),
    "arc_ekf_no_kf": (
        "report",
        {
            "estimator.motion_model": "arc",
            "estimator.kind": "ekf",
            "estimator.velocity_filter": "none",
        },
    ),
}


def _tracker_for(scenario) -> Tracker:
    """A tracker starting from the simulated run's initial estimate (its random error)."""
    # The estimator's records and the noise streams do not depend on the plant.
    ideal = scenario.model_copy(
        update={"plant": scenario.plant.model_copy(update={"kind": "ideal"})}
    )
    inputs, draws = kernel_inputs(ideal, draw=False)[0], reference_draws(ideal)
    pose0, twist0 = initial_estimate(inputs.est, draws.initial)
    return Tracker(scenario, pose0=pose0, twist0=twist0)


def _replay(tracker: Tracker, log: np.ndarray):
    """Drive the tracker with the log's readings; its estimate and command at every step."""
    estimates, commands = [], []
    dt = tracker.dt
    for k in range(log.shape[0]):
        t = k * dt
        twist = log[k, [C_ZV, C_ZW]]
        pose = log[k, [C_ZX, C_ZY, C_ZTH]]
        if not np.isnan(twist[0]):
            tracker.feed_twist(t, twist)
        if not np.isnan(pose[0]):
            tracker.feed_pose(t, pose)
        c = tracker.command(t)
        estimates.append(tuple(tracker.estimate()))
        commands.append((c.v, c.omega, c.v_dot, c.omega_dot, c.tau_right, c.tau_left, c.update))
    return np.array(estimates), np.array(commands, dtype=float)


@pytest.mark.parametrize("case", sorted(CASES))
def test_tracker_reproduces_the_simulated_run(case):
    name, overrides = CASES[case]
    scenario = load_scenario(name, overrides={**SHORT, **overrides})
    log = simulate(scenario).data
    tracker = _tracker_for(scenario)
    estimates, commands = _replay(tracker, log)
    assert tracker.rejected == np.nansum(log[:, C_REJ])
    assert tracker.repairs == np.nansum(log[:, C_REP])
    np.testing.assert_array_equal(estimates, log[:, [C_XH, C_YH, C_THH, C_VH, C_WH]])
    np.testing.assert_array_equal(commands[:, :4], log[:, [C_VC, C_WC, C_VCD, C_WCD]])
    np.testing.assert_array_equal(commands[:, 6], log[:, C_UPD])
    # The tracker's torques are the torque law's within the limit (what the KF takes); the
    # log's applied torques are those after the actuator chain, the same when there is none.
    limit = scenario.robot.torque_limit
    cut = np.array(
        [
            saturate_torques(r, l, math.inf if limit is None else limit)
            for r, l in log[:, [C_TRC, C_TLC]]
        ]
    )
    np.testing.assert_array_equal(commands[:, 4:6], cut)
    if scenario.actuator.model_dump() == load_scenario("report").actuator.model_dump():
        np.testing.assert_array_equal(commands[:, 4:6], log[:, [C_TR, C_TL]])


def test_tracker_reproduces_a_mujoco_run():
    # The robot's computer does not depend on the plant it drives.
    pytest.importorskip("mujoco")
    scenario = load_scenario("mujoco_report", overrides={"sim.duration": 1.0})
    log = simulate(scenario).data
    estimates, commands = _replay(_tracker_for(scenario), log)
    np.testing.assert_array_equal(estimates, log[:, [C_XH, C_YH, C_THH, C_VH, C_WH]])
    np.testing.assert_array_equal(commands[:, :4], log[:, [C_VC, C_WC, C_VCD, C_WCD]])
    np.testing.assert_array_equal(commands[:, 4:6], log[:, [C_TR, C_TL]])


def _run(name="report", **overrides):
    scenario = load_scenario(name, overrides={"sim.duration": 1.0, **overrides})
    return scenario, simulate(scenario).data


def _state(tracker: Tracker):
    return (tuple(tracker.estimate()), tracker.pose_cov.tolist(), tracker.twist_cov.tolist())


def test_a_reading_older_than_the_filter_is_refused_and_counted():
    scenario, log = _run()
    tracker, twin = _tracker_for(scenario), _tracker_for(scenario)
    dt = tracker.dt
    for k in range(40):
        for tr in (tracker, twin):
            tr.command(k * dt)
    before = _state(tracker)
    assert tracker.step == 39
    assert tracker.feed_pose(10 * dt, [0.5, 0.2, 0.1]) is False
    assert tracker.feed_twist(38.4 * dt, [0.3, 0.1]) is False
    assert (tracker.stale, tracker.rejected) == (2, 0)
    assert _state(tracker) == before
    # Refused means not fused: the tracker goes on as one that never got it.
    for k in range(40, 60):
        assert tracker.command(k * dt) == twin.command(k * dt)


def test_a_reading_of_the_current_step_after_its_command_is_fused_for_the_next():
    scenario, _ = _run()
    tracker, twin = _tracker_for(scenario), _tracker_for(scenario)
    dt = tracker.dt
    first = tracker.command(5 * dt)
    assert twin.command(5 * dt) == first
    assert tracker.feed_pose(5 * dt, [0.9, -0.4, 0.3]) is True
    assert tracker.command(5 * dt) == first
    assert tracker.estimate() != twin.estimate()
    assert tracker.command(6 * dt) != twin.command(6 * dt)


def test_a_reading_counts_at_the_nearest_step():
    scenario, log = _run(**{"controller.rate": 20.0})
    exact, jittered = _tracker_for(scenario), _tracker_for(scenario)
    dt = exact.dt
    rng = np.random.default_rng(3)
    for k in range(log.shape[0]):
        for tracker, offset in ((exact, 0.0), (jittered, rng.uniform(-0.49, 0.49) * dt)):
            t = k * dt + offset
            if not np.isnan(log[k, C_ZV]):
                tracker.feed_twist(t, log[k, [C_ZV, C_ZW]])
            if not np.isnan(log[k, C_ZX]):
                tracker.feed_pose(t, log[k, [C_ZX, C_ZY, C_ZTH]])
        assert jittered.command(k * dt + rng.uniform(-0.49, 0.49) * dt) == exact.command(k * dt)
        assert jittered.estimate() == exact.estimate()


def test_steps_not_asked_for_run_as_in_the_loop():
    # Asking for the command every 7th step only: the steps between still run the
    # controller (its torque is the KF's input, its error drives the neuron).
    scenario, log = _run()
    tracker = _tracker_for(scenario)
    dt = tracker.dt
    for k in range(log.shape[0]):
        if not np.isnan(log[k, C_ZV]):
            tracker.feed_twist(k * dt, log[k, [C_ZV, C_ZW]])
        if not np.isnan(log[k, C_ZX]):
            tracker.feed_pose(k * dt, log[k, [C_ZX, C_ZY, C_ZTH]])
        if k % 7 == 0:
            c = tracker.command(k * dt)
            assert (c.v, c.omega, c.v_dot, c.omega_dot) == tuple(log[k, [C_VC, C_WC, C_VCD, C_WCD]])
    assert tuple(tracker.estimate()) == tuple(log[-1, [C_XH, C_YH, C_THH, C_VH, C_WH]])


@pytest.mark.parametrize(
    ("method", "reading", "words"),
    [
        ("feed_pose", [0.0, math.nan, 0.0], "finite"),
        ("feed_pose", [0.0, 0.0], "shape (3,)"),
        ("feed_pose", [[0.0, 0.0, 0.0]], "shape (3,)"),
        ("feed_twist", [math.inf, 0.0], "finite"),
        ("feed_twist", [0.1, 0.2, 0.3], "shape (2,)"),
        ("feed_twist", ["fast", 0.0], "2 numbers"),
        ("feed_twist", None, "shape (2,)"),
    ],
)
def test_bad_readings_raise_a_clear_input_error(method, reading, words):
    scenario, _ = _run()
    tracker = Tracker(scenario)
    before = _state(tracker)
    with pytest.raises(InputError, match=re.escape(words)) as info:
        getattr(tracker, method)(0.0, reading)
    assert method in str(info.value)
    assert _state(tracker) == before and tracker.step == 0


@pytest.mark.parametrize("t", [math.nan, math.inf, "now", None])
def test_bad_times_raise_a_clear_input_error(t):
    tracker = Tracker(_run()[0])
    for call in (lambda: tracker.feed_twist(t, [0.0, 0.0]), lambda: tracker.command(t)):
        with pytest.raises(InputError, match="t must be"):
            call()


def test_time_going_back_or_a_wall_clock_stamp_is_refused():
    tracker = Tracker(_run()[0])
    tracker.command(0.5)
    with pytest.raises(InputError, match="before the tracker's time"):
        tracker.command(0.2)
    with pytest.raises(InputError, match="not a wall-clock time"):
        tracker.feed_pose(1.7e9, [0.0, 0.0, 0.0])
    assert tracker.step == round(0.5 / tracker.dt)


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        ({"sim.mode": "kinematic", "estimator.kind": "oracle"}, "sim.mode"),
        ({"estimator.kind": "oracle"}, "estimator.kind"),
        ({"controller.kind": "mpc"}, "controller.kind"),
    ],
)
def test_scenarios_without_a_filter_or_compiled_law_are_refused(overrides, words):
    scenario = load_scenario("report", overrides=overrides)
    with pytest.raises(InputError, match=words):
        Tracker(scenario)


@pytest.mark.parametrize(
    ("pose0", "twist0", "words"),
    [([0.0, 0.0], None, "pose0"), (None, [0.0, math.nan], "twist0")],
)
def test_bad_initial_estimates_raise_a_clear_input_error(pose0, twist0, words):
    with pytest.raises(InputError, match=words):
        Tracker(_run()[0], pose0=pose0, twist0=twist0)
