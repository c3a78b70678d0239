"""Online metrics: the accumulator the compiled loop runs on each row it writes gives, on
every preset, the metrics of the full record bit for bit, whatever rows the log keeps."""

from __future__ import annotations

import numpy as np
import pytest

from neurotrack.layout import N_COLUMNS, N_METRICS
from neurotrack.loop import initial_state, run_stretch, stretch_arguments
from neurotrack.lowering import kernel_inputs
from neurotrack.metrics import N_ACCUMULATOR, metric_vector, metrics_finish, metrics_start
from neurotrack.params import PLANT, PLANT_MUJOCO
from neurotrack.scenario import load_scenario, preset_names


def _inputs(scenario):
    """(physics or None, inputs, noise): the physics must outlive the run, whose plant
    record points into its model and data."""
    physics = None
    if PLANT.code(scenario.plant.kind) == PLANT_MUJOCO:
        from neurotrack.plants.mujoco import build_plant

        physics = build_plant(scenario)
    return (physics, *kernel_inputs(scenario, physics=physics))


def _run(scenario, keep, n_log_rows):
    """(online metrics, the log) of one run whose log keeps ``keep`` (see ``LoopState``)."""
    physics, inputs, noise = _inputs(scenario)
    v0, w0 = (float(x) for x in scenario.initial.twist)
    acc = np.empty(N_ACCUMULATOR)
    metrics_start(acc, v0, w0, float(scenario.metrics.settling_tolerance))
    log = np.full((n_log_rows, N_COLUMNS), np.nan)
    state = initial_state(inputs, noise, keep, acc)
    stopped, rows = run_stretch(inputs, log, state, 0, False, *stretch_arguments(inputs, state))
    assert not stopped and rows == scenario.n_steps + 1
    del physics
    online = np.empty(N_METRICS)
    metrics_finish(acc, float(scenario.sim.dt), online)
    return online, log


@pytest.mark.parametrize("preset", preset_names())
def test_online_metrics_equal_the_metrics_of_the_full_record(preset):
    scenario = load_scenario(preset, overrides={"sim.duration": 4.0})
    n = scenario.n_steps
    v0, w0 = (float(x) for x in scenario.initial.twist)
    online, log = _run(scenario, 1, n + 1)
    offline = np.empty(N_METRICS)
    metric_vector(
        log, float(scenario.sim.dt), v0, w0, float(scenario.metrics.settling_tolerance), offline
    )
    assert np.array_equal(online, offline, equal_nan=True)
    # The metrics are defined, not a NaN the two ways would share.
    assert np.isfinite(online[:4]).all()
    # No record (one scratch row), and every 7th row kept: the same metrics, and the kept rows
    # are the full record's.
    bare, _ = _run(scenario, 0, 1)
    assert np.array_equal(bare, offline, equal_nan=True)
    kept, sparse = _run(scenario, 7, n // 7 + 2)
    assert np.array_equal(kept, offline, equal_nan=True)
    assert np.array_equal(sparse[:-1], log[::7], equal_nan=True)
