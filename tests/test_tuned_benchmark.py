"""Tuned against tuned (``benchmark --tune-budget``): the same budget and seeds for every
controller, each on its own gains; the benchmark of the tuned controllers equals a
benchmark of the same gains set by hand; resume; refusals; and the pieces under it (list
entries in overrides, tied ranges, a study over several cells)."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import optuna
import pytest
from typer.testing import CliRunner

from neurotrack.batch import simulate_batch
from neurotrack.cli import app
from neurotrack.experiments.benchmark import (
    BenchmarkError,
    load_suite,
    parse_suite,
    plan_benchmark,
    run_benchmark,
)
from neurotrack.experiments.tune import (
    InfeasibleError,
    TuneError,
    evaluate,
    parse_param,
    plan_tune,
    tuned_scenario,
)
from neurotrack.experiments.tuned import (
    NATURAL_PARAMS,
    TUNING_OFFSET,
    TuningBudget,
    TuningError,
    best_trial,
    plan_tuning,
    tune_controllers,
    tuned_plan,
)
from neurotrack.layout import METRIC_INDEX
from neurotrack.params import CONTROLLER
from neurotrack.scenario import Scenario, ScenarioError, load_scenario, with_overrides

runner = CliRunner()

SUITE = """
description = "two cells, three controllers, 2 s runs"
trajectories = ["report", "line"]
variants = ["noisy"]
controllers = ["bioinspired", "conventional", "lqr"]
baseline = "bioinspired"
seeds = 3
seed_base = 5
[overrides]
"sim.duration" = 2.0
"""


def _suite(tmp_path: Path, text: str = SUITE) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    return plan_benchmark(load_suite(_suite(tmp_path_factory.mktemp("suite"))))


def _value_at(scenario: Scenario, key: str):
    node: object = scenario.model_dump()
    for part in key.split("."):
        name, _, index = part.partition("[")
        node = node[name]  # type: ignore[index]
        if index:
            node = node[int(index.rstrip("]"))]  # type: ignore[index]
    return node


# --- the pieces ---------------------------------------------------------------------------


def test_an_override_sets_one_list_entry_and_keeps_the_others():
    report = load_scenario("report")
    q = list(report.controller.lqr.q)
    changed = with_overrides(report, {"controller.lqr.q[1]": 9.5})
    assert changed.controller.lqr.q == [q[0], 9.5, q[2]]
    # A file that does not set the list: the entry is set on the schema's default.
    from_file = load_scenario("report", {"controller.mpc.r[0]": 3.0})
    assert from_file.controller.mpc.r[0] == 3.0
    assert from_file.controller.mpc.r[1] == report.controller.mpc.r[1]


@pytest.mark.parametrize(
    ("key", "piece"),
    [
        ("controller.lqr.q[3]", "q has 3 entries (indices 0 to 2)"),
        ("controller.c1[0]", "c1 is 2.0, not a list"),
        ("controller.lqr.nothing[0]", "controller.lqr has no key 'nothing'"),
    ],
)
def test_a_bad_list_entry_is_named(key, piece):
    with pytest.raises(ScenarioError, match=piece.replace("(", r"\(").replace(")", r"\)")):
        with_overrides(load_scenario("report"), {key: 1.0})


def test_a_tied_range_sets_every_key_to_one_value():
    p = parse_param("controller.b1,controller.d1=0.5:8:log")
    assert p.keys == ("controller.b1", "controller.d1")
    assert parse_param(p.text()) == p
    spec = plan_tune(load_scenario("report"), [p], ["position_rmse"], trials=1, heldout=2)
    tuned = tuned_scenario(spec, {"controller.b1": 2.5})
    assert tuned.controller.b1 == tuned.controller.d1 == 2.5
    with pytest.raises(TuneError, match="given twice for: controller.d1"):
        plan_tune(
            load_scenario("report"),
            [p, "controller.d1=1:2"],
            ["position_rmse"],
            trials=1,
            heldout=2,
        )
    with pytest.raises(TuneError, match="a key is named twice"):
        parse_param("controller.b1,controller.b1=1:2")


def test_a_study_over_cells_pools_each_cells_batch_cell_after_cell(plan):
    cells = [plan.scenario(c, "conventional") for c in plan.cell_names]
    spec = plan_tune(
        cells[0],
        ["controller.c1=0.5:5"],
        ["position_rmse", "control_effort"],
        trials=1,
        runs_per_trial=3,
        heldout=2,
        cells=cells,
        seed_base=40,
    )
    assert spec.tuning_seeds.tolist() == [40, 41, 42]
    got, diverged = evaluate(spec, {"controller.c1": 1.5}, spec.tuning_seeds)
    columns = [METRIC_INDEX["position_rmse"], METRIC_INDEX["control_effort"]]
    expected = np.concatenate(
        [
            simulate_batch(
                with_overrides(cell, {"controller.c1": 1.5}), seeds=spec.tuning_seeds
            ).metrics[:, columns]
            for cell in cells
        ]
    )
    assert diverged == 0
    assert got.shape == (6, 2)
    np.testing.assert_array_equal(got, expected)


# --- the request ------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(NATURAL_PARAMS))
def test_each_kinds_natural_ranges_hold_its_default_gains(kind):
    """The ranges are the kind's own gains: every key exists, and the untuned default
    lies inside its range (tuning can keep the defaults)."""
    default = load_scenario("report", {"controller.kind": kind})
    for text in NATURAL_PARAMS[kind]:
        p = parse_param(text)
        for key in p.keys:
            value = _value_at(default, key)
            assert p.low <= value <= p.high, (kind, key, value)
        assert p.key.startswith("controller.")
        assert not p.key.startswith(("controller.c4", "controller.c5"))  # shared torque law


def test_every_built_in_kind_but_python_has_natural_ranges():
    assert set(NATURAL_PARAMS) == set(CONTROLLER.names) - {"python"}


def test_every_controller_gets_the_same_budget_and_seeds_on_its_own_ranges(plan):
    budget = TuningBudget(trials=7, runs_per_trial=4, sampler_seed=3)
    specs = plan_tuning(plan, budget)
    assert list(specs) == plan.controller_names
    first = int(plan.seeds[0]) + TUNING_OFFSET
    for label, spec in specs.items():
        assert spec.trials == 7 and spec.runs_per_trial == 4
        assert spec.sampler == "tpe" and spec.sampler_seed == 3
        assert spec.tuning_seeds.tolist() == list(range(first, first + 4))
        assert not set(spec.tuning_seeds) & set(plan.seeds.tolist())
        assert [p.text() for p in spec.params] == [
            parse_param(t).text() for t in NATURAL_PARAMS[label]
        ]
        assert spec.cells == tuple(plan.scenario(c, label) for c in plan.cell_names)
        assert spec.study_name.startswith(f"tiny-{label}-")


def test_a_suites_tune_params_replace_the_natural_ranges(tmp_path):
    text = SUITE + '\n[tune_params]\nconventional = ["controller.c2=1:10"]\n'
    plan = plan_benchmark(load_suite(_suite(tmp_path, text)))
    specs = plan_tuning(plan, TuningBudget(trials=1))
    assert [p.key for p in specs["conventional"].params] == ["controller.c2"]
    assert len(specs["bioinspired"].params) == len(NATURAL_PARAMS["bioinspired"])


@pytest.mark.parametrize(
    ("text", "piece"),
    [
        (SUITE + '[tune_params]\nmpc = ["controller.c1=1:2"]\n', "tune_params.mpc: not one of"),
        (SUITE + "[tune_params]\nlqr = []\n", "tune_params.lqr must be a non-empty list"),
        ('tune_params = "x"\n' + SUITE, "tune_params must be a table"),
    ],
)
def test_bad_tune_params_are_named(tmp_path, text, piece):
    with pytest.raises(BenchmarkError, match=piece):
        load_suite(_suite(tmp_path, text))


def test_a_python_controller_without_ranges_is_refused(tmp_path):
    suite = parse_suite(
        {
            "trajectories": ["report"],
            "variants": ["nominal"],
            "controllers": {
                "bioinspired": {},
                "mine": {"kind": "python", "spec": "examples.python_controller:Conventional"},
            },
        },
        "mine",
        "test",
        None,
    )
    plan = plan_benchmark(suite)
    with pytest.raises(TuningError, match="controller mine .python. has no natural parameters"):
        plan_tuning(plan, TuningBudget(trials=1))


# --- the studies and the tuned benchmark --------------------------------------------------


@pytest.fixture(scope="module")
def tuned(plan):
    budget = TuningBudget(trials=4, runs_per_trial=2)
    specs = plan_tuning(plan, budget)
    out = tune_controllers(specs, None)
    return budget, specs, out


def test_the_best_trial_is_the_least_objective_of_its_study(tuned):
    _, specs, out = tuned
    for label, t in out.items():
        complete = [v for v in t.result.study.trials if v.state.name == "COMPLETE"]
        assert len(complete) == 4
        assert t.value == min(v.values[0] for v in complete)
        assert t.result.spec is specs[label]


def test_the_tuned_benchmark_equals_a_benchmark_of_those_gains_set_by_hand(plan, tuned):
    """Oracle: a suite whose controller tables carry the tuned values, run without any
    tuning, gives the same metrics bit for bit on the benchmark's seeds."""
    budget, _, out = tuned
    tuned_p = tuned_plan(plan, budget, out)
    by_hand = dict(plan.suite.controllers)
    for label, t in out.items():
        by_hand[label] = {**by_hand[label], **t.overrides}
    suite = parse_suite(
        {
            "trajectories": list(plan.suite.trajectories.values()),
            "variants": ["noisy"],
            "controllers": {
                label: {k.removeprefix("controller."): v for k, v in s.items()}
                for label, s in by_hand.items()
            },
            "seeds": int(plan.seeds.size),
            "seed_base": int(plan.seeds[0]),
            "overrides": dict(plan.suite.overrides),
        },
        "by_hand",
        "test",
        None,
    )
    a = run_benchmark(tuned_p)
    b = run_benchmark(plan_benchmark(suite))
    np.testing.assert_array_equal(a.metrics, b.metrics)
    # Only the tuned keys differ from the untuned plan's scenarios.
    for (cell, label), scenario in tuned_p.scenarios.items():
        assert scenario == with_overrides(plan.scenario(cell, label), out[label].overrides)
        assert scenario != plan.scenario(cell, label)
    assert tuned_p.manifest()["tuning"]["controllers"]["lqr"]["best_trial"] == out["lqr"].number
    assert "## Tuning" in a.leaderboard_md()


def test_a_study_where_every_trial_failed_has_no_best(plan):
    spec = plan_tuning(plan, TuningBudget(trials=1))["conventional"]
    study = optuna.create_study()
    study.add_trial(optuna.trial.create_trial(state=optuna.trial.TrialState.FAIL))
    with pytest.raises(InfeasibleError, match="controller conventional: every one of its 1"):
        best_trial("conventional", spec, study)


# --- the command line ----------------------------------------------------------------------


def _bench(*args: str):
    return runner.invoke(app, ["benchmark", *args], catch_exceptions=False)


def _trial_counts(db: Path) -> dict[str, int]:
    with sqlite3.connect(db) as con:
        rows = con.execute(
            "SELECT s.study_name, COUNT(t.trial_id) FROM studies s "
            "JOIN trials t ON t.study_id = s.study_id GROUP BY s.study_name"
        ).fetchall()
    return {name.split("-")[1]: n for name, n in rows}  # tiny-<label>-<digest>


def test_cli_tunes_resumes_continues_and_refuses_another_request(tmp_path):
    suite = str(_suite(tmp_path))
    out = tmp_path / "out"
    args = ["--suite", suite, "--controllers", "bioinspired,conventional", "--no-figures"]
    first = _bench(*args, "--tune-budget", "2", "--tune-runs", "1", "--out", str(out))
    assert first.exit_code == 0, first.output
    db = out / "tuning" / "study.db"
    assert _trial_counts(db) == {"bioinspired": 2, "conventional": 2}
    record = json.loads((out / "tuning" / "tuned.json").read_text())
    assert record["trials"] == 2 and set(record["controllers"]) == {"bioinspired", "conventional"}
    summary = json.loads((out / "benchmark.json").read_text())
    assert summary["tuning"]["tuning_seeds"] == [5 + TUNING_OFFSET, 5 + TUNING_OFFSET]
    board = (out / "leaderboard.md").read_text()
    # Run again: nothing is re-tuned, the tables are the same bytes.
    again = _bench(*args, "--tune-budget", "2", "--tune-runs", "1", "--out", str(out))
    assert again.exit_code == 0, again.output
    assert _trial_counts(db) == {"bioinspired": 2, "conventional": 2}
    assert (out / "leaderboard.md").read_text() == board
    # A larger budget continues the same studies.
    more = _bench(*args, "--tune-budget", "3", "--tune-runs", "1", "--out", str(out))
    assert more.exit_code == 0, more.output
    assert _trial_counts(db) == {"bioinspired": 3, "conventional": 3}
    # Another request (other tuning seeds) is refused before anything is touched.
    other = _bench(*args, "--tune-budget", "3", "--tune-runs", "2", "--out", str(out))
    assert other.exit_code == 2
    assert "holds a tuned benchmark of another request" in other.output
    assert _trial_counts(db) == {"bioinspired": 3, "conventional": 3}


def test_cli_refuses_a_directory_that_is_not_a_tuned_benchmark(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine", encoding="utf-8")
    result = _bench("--suite", str(_suite(tmp_path)), "--tune-budget", "1", "--out", str(out))
    assert result.exit_code == 2
    assert "is not a tuned benchmark" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize(
    ("args", "piece"),
    [
        (["--tune-objective", "speed"], "unknown objective metric 'speed'"),
        (["--tune-statistic", "max"], "unknown statistic 'max'"),
    ],
)
def test_cli_bad_tuning_requests_exit_2_and_write_nothing(tmp_path, args, piece):
    out = tmp_path / "out"
    result = _bench(
        "--suite", str(_suite(tmp_path)), "--tune-budget", "1", "--out", str(out), *args
    )
    assert result.exit_code == 2
    assert piece in result.output
    assert not out.exists()
