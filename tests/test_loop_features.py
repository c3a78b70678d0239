"""The features a run does not use are left out of its compiled loop (``run_stretch`` takes
None for each): the loop without them gives the record of the loop with all of them, bit for
bit, and a loop without a feature refuses a run that uses it.  A command that runs several
scenarios compiles one loop, for the union of their features."""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from neurotrack.batch import loop_features, run_batch, simulate_batch
from neurotrack.errors import InputError
from neurotrack.experiments.benchmark import load_suite, plan_benchmark, run_benchmark
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import (
    LoopFeatures,
    feature_flags,
    initial_state,
    run_stretch,
    stretch_arguments,
)
from neurotrack.lowering import kernel_inputs
from neurotrack.reference import reference_table
from neurotrack.scenario import load_scenario
from neurotrack.simulate import simulate

# Every feature compiled in (one more signature of the loop, shared by the cases below).
ALL_ON = (True, True, True, True, True)
RESETS = {"estimator.gate_probability": 0.5, "estimator.gate_reset": 2}
# A LoopFeatures' fields, each on or off.
FLAGS = st.tuples(*[st.booleans()] * len(LoopFeatures._fields))


def _record(scenario, flags=None):
    """The full record of a run, through the loop with ``flags`` (default: the run's own)."""
    inputs, noise = kernel_inputs(scenario)
    state = initial_state(inputs, noise, 1, np.empty(0))
    priors, *own = stretch_arguments(inputs, state)
    log = np.full((scenario.n_steps + 1, N_COLUMNS), np.nan)
    stopped, rows = run_stretch(inputs, log, state, 0, False, priors, *(flags or own))
    assert not stopped and rows == scenario.n_steps + 1
    return log


@pytest.mark.parametrize(
    ("preset", "overrides", "uses"),
    [
        ("report", {}, (None, None, None, None, None)),
        # A gate that rejects half the good readings: its resets fire (see the test below).
        ("report", RESETS, (None, None, None, True, None)),
        ("encoders", {}, (None, None, True, None, None)),
        ("report", {"controller.kind": "pure_pursuit"}, (True, None, None, None, None)),
        ("report", {"controller.kind": "lqr"}, (None, True, None, None, None)),
        # The EKF's predict and update, and the gate reset's second update through it.
        ("report", {"estimator.kind": "ekf", **RESETS}, (None, None, None, True, True)),
    ],
)
def test_the_loop_without_the_unused_features_gives_the_full_loops_record(preset, overrides, uses):
    scenario = load_scenario(preset, overrides={"sim.duration": 3.0, **overrides})
    inputs, _ = kernel_inputs(scenario, draw=False)
    assert feature_flags(inputs) == uses
    pruned = _record(scenario)
    assert np.isfinite(pruned).any(axis=0).sum() > 40
    assert np.array_equal(pruned, _record(scenario, ALL_ON), equal_nan=True)


@pytest.mark.parametrize("estimator", ["ukf", "ekf"])
def test_the_gate_reset_cases_reset_their_gates(estimator):
    """The cases above exercise the gate reset, through the UKF and the EKF: without it
    the record is another."""
    overrides = {"sim.duration": 3.0, "estimator.kind": estimator, **RESETS}
    with_resets = _record(load_scenario("report", overrides=overrides))
    without = _record(
        load_scenario("report", overrides={**overrides, "estimator.gate_reset": None})
    )
    assert not np.array_equal(with_resets, without, equal_nan=True)


@pytest.mark.parametrize(
    ("preset", "overrides"),
    [
        ("report", {"controller.kind": "pure_pursuit"}),
        ("report", {"controller.kind": "lqr"}),
        ("encoders", {}),
        ("report", {"estimator.gate_reset": 3}),
        ("report", {"estimator.kind": "ekf"}),
    ],
)
def test_a_loop_without_a_feature_refuses_a_run_that_uses_it(preset, overrides):
    scenario = load_scenario(preset, overrides={"sim.duration": 0.5, **overrides})
    with pytest.raises(ValueError, match="turned off"):
        _record(scenario, (None, None, None, None, None))


# --- a command's runs share one compiled loop -------------------------------------------------


@given(FLAGS, FLAGS)
def test_union_is_each_features_or(a, b):
    union = LoopFeatures(*a).union(LoopFeatures(*b))
    assert union == LoopFeatures(*(x or y for x, y in zip(a, b, strict=True)))
    assert LoopFeatures(*a).union(None) == LoopFeatures(*a)


@given(FLAGS)
def test_the_loops_arguments_are_true_for_the_features_used_and_none_for_the_others(a):
    arguments = LoopFeatures(*a).arguments()
    assert len(arguments) == len(a)
    assert all(arg is (True if used else None) for arg, used in zip(arguments, a, strict=True))


def test_stretch_arguments_give_the_priors_when_a_feature_asks_for_the_replay():
    inputs, noise = kernel_inputs(load_scenario("report"))
    state = initial_state(inputs, noise, 1, np.empty(0))
    assert stretch_arguments(inputs, state) == (None, None, None, None, None, None)
    priors, *flags = stretch_arguments(inputs, state, LoopFeatures(replay=True, lqr=True))
    assert priors[0] is state.prior and priors[1] is state.tau_history
    assert flags == [None, True, None, None, None]


def test_loop_features_are_the_union_of_the_scenarios():
    report = load_scenario("report")
    pursuit = load_scenario("report", overrides={"controller.kind": "pure_pursuit"})
    faults = load_scenario("faults")  # refilters, and resets the gate
    assert loop_features([report]) == LoopFeatures()
    assert loop_features([report, pursuit]) == LoopFeatures(pursuit=True)
    assert loop_features([pursuit, faults]) == LoopFeatures(replay=True, pursuit=True, resets=True)
    assert loop_features([]) == LoopFeatures()
    # A MuJoCo scenario's features, without its robot built (the plant has none).
    on_mujoco = load_scenario("faults", overrides={"plant.kind": "mujoco"})
    assert loop_features([on_mujoco]) == loop_features([faults])


@pytest.mark.parametrize("bad", [{"pursuit": True}, (True, False, False, False, False), "lqr"])
def test_features_that_are_not_loop_features_are_refused(bad):
    scenario = load_scenario("report", overrides={"sim.duration": 0.1})
    for run in (
        lambda: simulate(scenario, features=bad),
        lambda: simulate_batch(scenario, n_runs=2, features=bad),
    ):
        with pytest.raises(InputError, match="features must be a neurotrack.loop.LoopFeatures"):
            run()


def test_a_run_given_more_features_gives_the_same_record():
    # The features a run does not use only make its loop larger; the run skips them.
    scenario = load_scenario("report", overrides={"sim.duration": 3.0})
    more = LoopFeatures(pursuit=True, lqr=True, encoders=True, resets=True, ekf=True)
    own, larger = simulate(scenario).data, simulate(scenario, features=more).data
    assert np.array_equal(own, larger, equal_nan=True)


def test_a_benchmark_of_several_controllers_compiles_one_batch_loop():
    # Pure pursuit, LQR and backstepping in a faults cell (replay, gate reset) and a nominal
    # one: six combinations of features, which one loop compiled for their union serves.
    suite = load_suite("smoke")
    suite = dataclasses.replace(
        suite,
        variants=MappingProxyType(
            {"nominal": {}, "faults": load_suite("default").variants["faults"]}
        ),
    )
    plan = plan_benchmark(suite, ["bioinspired", "pure_pursuit", "lqr"], seeds=2)
    before = len(run_batch.signatures)
    result = run_benchmark(plan, workers=1)
    assert not result.diverged.any()
    assert len(run_batch.signatures) - before <= 1


def test_a_run_reading_its_reference_from_the_table_gives_the_same_record():
    """The loop's two sources of the reference: step by step (a single run) and the table a
    batch computes once (``reference_table``); a table of another run is refused."""
    scenario = load_scenario("figure8", overrides={"sim.duration": 3.0})
    inputs, noise = kernel_inputs(scenario)
    assert inputs.references.shape == (0, 7)
    table = reference_table(inputs.ref, inputs.sim.dt, inputs.sim.n_steps)

    def record(references):
        tabled = inputs._replace(references=references)
        state = initial_state(tabled, noise, 1, np.empty(0))
        log = np.full((scenario.n_steps + 1, N_COLUMNS), np.nan)
        run_stretch(tabled, log, state, 0, False, *stretch_arguments(tabled, state))
        return log

    np.testing.assert_array_equal(record(table), _record(scenario))
    with pytest.raises(ValueError, match="reference table"):
        record(table[:-1])
