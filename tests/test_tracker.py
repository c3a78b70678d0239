"""The step API: a Tracker driven with a simulated run's readings is that run's computer.

The oracle is the simulated run itself (``neurotrack.simulate``): its log holds the readings
that reached the filters at each step (NaN where none came), the estimate the controller read
and the command it gave.  A Tracker fed those readings step by step must give the same
estimates and commands, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from neurotrack import load_scenario, simulate
from neurotrack.errors import InputError
from neurotrack.layout import (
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
from neurotrack.lowering import kernel_inputs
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
    "faults": ("faults", {}),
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
}


def _tracker_for(scenario) -> Tracker:
    """A tracker starting from the simulated run's initial estimate (its random error)."""
    inputs, draws = kernel_inputs(scenario)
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
    estimates, commands = _replay(_tracker_for(scenario), log)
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
