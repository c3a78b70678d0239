"""Fair tuning: parsing, the statistics, the study (optimum, resume, several processes,
constraints, failures), the held-out validation and the tune directory."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.figure import Figure
from typer.testing import CliRunner

import neurotrack.io.tune as io_tune
from neurotrack.batch import simulate_batch
from neurotrack.cli import app
from neurotrack.errors import InputError
from neurotrack.experiments.tune import (
    HELDOUT_OFFSET,
    Constraint,
    ParamRange,
    TuneError,
    constraint_statistic,
    parse_constraint,
    parse_param,
    plan_tune,
    run_study,
    statistic,
    validate,
)
from neurotrack.io.tune import write_tune
from neurotrack.layout import METRIC_INDEX
from neurotrack.scenario import load_scenario
from neurotrack.simulate import simulate

SHORT = {"sim.duration": 3.0, "controller.kind": "conventional"}
"""3 s runs of the report under the conventional law, whose gains all act on the loop."""


def short(**more: object):
    return load_scenario("report", {**SHORT, **more})


def sqlite(path: Path) -> str:
    return f"sqlite:///{path}"


def tune_cli(*args: str):
    return CliRunner().invoke(app, ["tune", *args], catch_exceptions=False)


SETS = ["--set", "sim.duration=3.0", "--set", "controller.kind=conventional"]

# ---------------------------------------------------------------- parsing


def test_parse_param_reads_ranges_and_flags():
    assert parse_param("controller.c1=0.1:20:log") == ParamRange("controller.c1", 0.1, 20.0, True)
    assert parse_param("controller.mpc.horizon=10:60:int") == ParamRange(
        "controller.mpc.horizon", 10.0, 60.0, False, True
    )
    assert parse_param(" controller.c3 = 0.5:30") == ParamRange("controller.c3", 0.5, 30.0)
    p = parse_param("controller.c1=1:20:int:log")
    assert parse_param(p.text()) == p


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("controller.c1=5:1", "LO < HI"),
        ("controller.c1=2:2", "LO < HI"),
        ("controller.c1=0:20:log", "LO > 0"),
        ("controller.c1=-1:20:log", "LO > 0"),
        ("controller.c1=0.5:3:int", "whole-number"),
        ("controller.c1=1:3:cubic", "flags"),
        ("controller.c1=a:3", "numbers"),
        ("controller.c1=1:inf", "finite"),
        ("controller.c1", "KEY=LO:HI"),
        ("c1=1:2", "dotted"),
    ],
)
def test_parse_param_refuses_bad_ranges(text, words):
    with pytest.raises(TuneError, match=words) as info:
        parse_param(text)
    assert isinstance(info.value, InputError)


def test_parse_constraint():
    assert parse_constraint("peak_torque<=15") == Constraint("peak_torque", "<=", 15.0)
    assert parse_constraint(" settling_time >= 0.5 ") == Constraint("settling_time", ">=", 0.5)
    c = parse_constraint("peak_torque<=15")
    assert c.violation(14.0) < 0 < c.violation(16.0)
    for text, words in [
        ("peak_torque<15", "malformed"),
        ("peak_torque=15", "malformed"),
        ("peak_torque<=", "malformed"),
        ("peak_torq<=15", "unknown constraint metric 'peak_torq'"),
        ("peak_torque<=abc", "not a finite number"),
        ("peak_torque<=nan", "not a finite number"),
    ]:
        with pytest.raises(TuneError, match=words):
            parse_constraint(text)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"params": ["controller.c11=1:2"]}, "c11"),
        ({"params": ["robot.colour=1:2"]}, "colour"),
        ({"params": ["controller.c1=0:2"]}, "controller.c1"),  # the schema wants c1 > 0
        ({"params": ["sim.seed=0:9:int"]}, "sim.seed"),
        ({"params": ["controller.c1=1:2", "controller.c1=3:4"]}, "twice"),
        ({"params": []}, "nothing to tune"),
        ({"objectives": ["position_rmsee"]}, "unknown objective metric 'position_rmsee'"),
        ({"objectives": []}, "no objective"),
        ({"constraints": ["peak_torque<15"]}, "malformed --constraint"),
        ({"statistic": "median"}, "unknown statistic"),
        ({"sampler": "anneal"}, "unknown sampler"),
        ({"sampler": "cmaes", "constraints": ["peak_torque<=15"]}, "CMA-ES"),
        ({"trials": 0}, "trials"),
        ({"heldout": 1}, "held-out"),
    ],
)
def test_plan_tune_refuses_bad_requests(kwargs, words):
    request = {"params": ["controller.c1=0.5:5"], "objectives": ["position_rmse"], **kwargs}
    with pytest.raises(TuneError, match=words):
        plan_tune(short(), **request)


@pytest.mark.parametrize(
    "args",
    [
        ["--param", "controller.c1=5:1"],
        ["--param", "controller.c1=0:5:log"],
        ["--param", "controller.cx=1:5"],
        ["--param", "controller.c1=1:5", "--objective", "rmse"],
        ["--param", "controller.c1=1:5", "--constraint", "peak_torque~15"],
    ],
)
def test_cli_refuses_bad_requests_with_exit_2_and_writes_nothing(tmp_path, args):
    out = tmp_path / "out"
    argv = ["report", *SETS, "--objective", "position_rmse", *args, "--out", str(out)]
    if "--objective" in args:
        argv.remove("position_rmse")
        argv.remove("--objective")
    result = tune_cli(*argv)
    assert result.exit_code == 2, result.output
    assert "error:" in result.output
    assert not out.exists()


def test_cli_refuses_an_out_dir_that_is_not_a_tune_directory(tmp_path):
    (tmp_path / "keep.txt").write_text("mine", encoding="utf-8")
    result = tune_cli(
        "report",
        *SETS,
        "--param",
        "controller.c1=1:5",
        "--objective",
        "position_rmse",
        "--out",
        str(tmp_path),
        "--trials",
        "1",
    )
    assert result.exit_code == 2
    assert "is not a tuning study" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


@pytest.mark.parametrize(("sampler", "package"), [("cmaes", "cmaes"), ("gp", "torch")])
def test_a_sampler_without_its_package_is_refused_by_name(monkeypatch, sampler, package):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == package else real(name, *a)
    )
    with pytest.raises(TuneError, match=f"pip install {package}"):
        plan_tune(short(), ["controller.c1=1:5"], ["position_rmse"], sampler=sampler)


def test_missing_optuna_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna now raises ImportError
    spec = plan_tune(short(), ["controller.c1=1:5"], ["position_rmse"])  # works without it
    with pytest.raises(TuneError, match=r'pip install "neurotrack\[tune\]"'):
        run_study(spec, "sqlite:///:memory:")


# ---------------------------------------------------------------- statistics


def test_cvar90_is_the_mean_of_the_worst_tenth():
    x = np.arange(1.0, 21.0)  # 20 values: the worst 10 % are 19 and 20
    assert statistic(x, "cvar90") == 19.5
    assert statistic(np.array([3.0, 1.0, 2.0]), "cvar90") == 3.0  # at least one
    assert statistic(np.array([1.0, np.nan, 5.0]), "mean") == 3.0
    assert math.isnan(statistic(np.array([np.nan]), "mean"))


@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=60))
def test_cvar90_lies_between_the_mean_and_the_maximum(values):
    x = np.array(values)
    mean, cvar = statistic(x, "mean"), statistic(x, "cvar90")
    assert mean - 1e-6 * (1 + abs(mean)) <= cvar <= x.max() + 1e-9
    worst = max(1, math.ceil(0.1 * x.size - 1e-9))
    assert cvar == pytest.approx(np.sort(x)[::-1][:worst].mean(), rel=1e-12, abs=1e-9)


def test_cvar90_of_a_lower_bound_takes_the_smallest_values():
    spec = plan_tune(short(), ["controller.c1=1:5"], ["position_rmse"], statistic="cvar90")
    x = np.arange(1.0, 21.0)
    assert constraint_statistic(x, spec, parse_constraint("settling_time>=0")) == 1.5
    assert constraint_statistic(x, spec, parse_constraint("settling_time<=0")) == 19.5


def test_seeds_are_common_and_disjoint():
    spec = plan_tune(
        short(**{"sim.seed": 7}),
        ["controller.c1=1:5"],
        ["position_rmse"],
        runs_per_trial=5,
        heldout=3,
    )
    assert spec.tuning_seeds.tolist() == [7, 8, 9, 10, 11]
    assert spec.heldout_seeds.tolist() == [7 + HELDOUT_OFFSET + i for i in range(3)]
    # The budget is not part of the study's identity, everything else is.
    assert (
        plan_tune(
            short(**{"sim.seed": 7}),
            ["controller.c1=1:5"],
            ["position_rmse"],
            runs_per_trial=5,
            heldout=3,
            trials=99,
        ).study_name
        == spec.study_name
    )
    assert plan_tune(short(), ["controller.c1=1:5"], ["position_rmse"]).study_name != (
        spec.study_name
    )


# ---------------------------------------------------------------- the study


def test_monotone_metric_is_minimised_at_the_lower_bound(tmp_path):
    # The conventional law's start-up jump is that of v_r = v_d cos e_θ + C1 e_D (45) at
    # t = 0: it grows with C1, so its minimum over [0.1, 20] is at C1 = 0.1.  Oracle:
    # the metric at the bound, simulated directly.  20 TPE trials, seed 0, must come
    # within 10 % of it.
    s = short()
    spec = plan_tune(
        s, ["controller.c1=0.1:20:log"], ["velocity_jump"], trials=20, runs_per_trial=4, heldout=4
    )
    study = run_study(spec, sqlite(tmp_path / "s.db"))
    result = validate(spec, study)
    at_bound = simulate_batch(
        load_scenario("report", {**SHORT, "controller.c1": 0.1}), seeds=spec.tuning_seeds
    ).metrics[:, METRIC_INDEX["velocity_jump"]]
    best = result.best[0]
    assert best.tuning["velocity_jump"].statistic <= 1.10 * at_bound.mean()
    assert best.params["controller.c1"] < 0.2


def test_interior_optimum_matches_a_dense_grid(tmp_path):
    # The conventional law's C1 trades the start-up transient (small C1: slow decay of
    # e_D) against over-shoot (large C1): position_rmse has an interior minimum.  Oracle:
    # a grid of 61 log-spaced C1 on the same seeds.  25 TPE trials, seed 0, must come
    # within 1 % of the grid's minimum, at a C1 within 25 % of the grid's arg-min.
    s = short()
    spec = plan_tune(
        s, ["controller.c1=0.1:50:log"], ["position_rmse"], trials=25, runs_per_trial=4, heldout=4
    )
    grid = np.geomspace(0.1, 50, 61)
    seeds = np.tile(spec.tuning_seeds, grid.size)
    overrides = [{"controller.c1": float(c)} for c in grid for _ in spec.tuning_seeds]
    values = simulate_batch(s, seeds=seeds, overrides=overrides).metrics[
        :, METRIC_INDEX["position_rmse"]
    ]
    means = values.reshape(grid.size, -1).mean(axis=1)
    c_star = grid[np.argmin(means)]
    assert 0.5 < c_star < 20  # interior, so the test is about finding it
    result = validate(spec, run_study(spec, sqlite(tmp_path / "s.db")))
    best = result.best[0]
    assert best.tuning["position_rmse"].statistic <= 1.01 * means.min()
    assert abs(math.log(best.params["controller.c1"] / c_star)) < math.log(1.25)


def test_resume_continues_the_same_study_and_equals_an_uninterrupted_one(tmp_path):
    s = short()
    ask = {
        "params": ["controller.c1=0.5:5", "controller.c3=0.5:10"],
        "objectives": ["position_rmse"],
        "runs_per_trial": 3,
        "heldout": 3,
    }
    url = sqlite(tmp_path / "resumed.db")
    first = run_study(plan_tune(s, trials=5, **ask), url)
    before = [(t.number, t.params) for t in first.get_trials()]
    spec = plan_tune(s, trials=8, **ask)
    resumed = run_study(spec, url)
    trials = resumed.get_trials()
    assert [t.number for t in trials] == list(range(8))
    assert [(t.number, t.params) for t in trials[:5]] == before
    assert run_study(spec, url).get_trials() == trials  # the total is held: nothing to do
    straight = run_study(spec, sqlite(tmp_path / "straight.db"))
    assert validate(spec, straight).trials_csv() == validate(spec, resumed).trials_csv()


def test_same_seed_same_study_other_seed_other_study(tmp_path):
    s = short()
    ask = {
        "params": ["controller.c1=0.5:5"],
        "objectives": ["position_rmse"],
        "trials": 6,
        "runs_per_trial": 3,
        "heldout": 3,
    }
    spec = plan_tune(s, **ask)
    a = validate(spec, run_study(spec, sqlite(tmp_path / "a.db")))
    b = validate(spec, run_study(spec, sqlite(tmp_path / "b.db")))
    assert a.trials_csv() == b.trials_csv()
    assert a.summary() == b.summary()
    other = plan_tune(s, sampler_seed=1, **ask)
    c = validate(other, run_study(other, sqlite(tmp_path / "c.db")))
    assert c.trials_csv() != a.trials_csv()


def test_two_processes_on_one_study_reach_the_total(tmp_path):
    out = tmp_path / "out"
    argv = [
        sys.executable,
        "-m",
        "neurotrack.cli",
        "tune",
        "report",
        *SETS,
        "--param",
        "controller.c1=0.5:5",
        "--objective",
        "position_rmse",
        "--trials",
        "10",
        "--runs-per-trial",
        "3",
        "--heldout",
        "3",
        "--out",
        str(out),
        "--no-figures",
        "--quiet",
    ]
    procs = [subprocess.Popen(argv, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    # The storage, not trials.csv: each process writes that file from the trials it saw.
    name = json.loads((out / "tune.json").read_text(encoding="utf-8"))["study_name"]
    trials = optuna.load_study(study_name=name, storage=sqlite(out / "study.db")).get_trials()
    numbers = [t.number for t in trials]
    # Each process counts the finished trials before each of its own: at most one over.
    assert 10 <= len(numbers) <= 11
    assert numbers == list(range(len(numbers)))
    assert {t.state.name for t in trials} == {"COMPLETE"}


def test_impossible_constraint_is_an_infeasible_study_not_a_crash(tmp_path):
    out = tmp_path / "out"
    result = tune_cli(
        "report",
        *SETS,
        "--param",
        "controller.c1=0.5:5",
        "--objective",
        "position_rmse",
        "--constraint",
        "position_rmse<=0",
        "--trials",
        "4",
        "--runs-per-trial",
        "2",
        "--heldout",
        "2",
        "--out",
        str(out),
        "--no-figures",
    )
    assert result.exit_code == 1
    assert "no trial met the constraints" in result.output
    assert "position_rmse<=0" in result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "neurotrack.json",
        "study.db",
        "summary.json",
        "trials.csv",
        "tune.json",
    ]
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["best"] == [] and summary["feasible_trials"] == 0
    assert summary["trials_by_state"] == {"COMPLETE": 4}


def test_a_feasible_constraint_keeps_the_best_within_it(tmp_path):
    # Larger C1 lowers the rmse (up to about 3) but raises the peak torque: a bound on
    # the torque moves the optimum to the torque-feasible side.
    s = short()
    spec = plan_tune(
        s,
        ["controller.c1=0.1:3:log"],
        ["position_rmse"],
        constraints=["peak_torque<=15"],
        trials=15,
        runs_per_trial=3,
        heldout=3,
    )
    result = validate(spec, run_study(spec, sqlite(tmp_path / "s.db")))
    assert result.best
    assert result.best[0].tuning["peak_torque"].statistic <= 15
    rows = [r.split(",") for r in result.trials_csv().splitlines()[1:]]
    infeasible = [r for r in rows if r[-2] == "false"]
    assert infeasible and all(float(r[4]) > 15 for r in infeasible)


def test_diverging_trials_are_failed_trials(tmp_path):
    # The torque law's explicit step is unstable for C4·dt beyond about 2 (dt = 0.01 s):
    # C4 above 500 diverges, below 200 does not (checked on these seeds below).
    s = short()
    spec = plan_tune(
        s, ["controller.c4=100:5000:log"], ["position_rmse"], trials=8, runs_per_trial=2, heldout=2
    )
    study = run_study(spec, sqlite(tmp_path / "s.db"))
    states = {t.number: (t.state.name, t.params["controller.c4"]) for t in study.get_trials()}
    assert len(states) == 8
    assert {"FAIL", "COMPLETE"} <= {state for state, _ in states.values()}
    for state, c4 in states.values():
        diverged = simulate_batch(
            load_scenario("report", {**SHORT, "controller.c4": c4}), seeds=spec.tuning_seeds
        ).diverged.any()
        assert (state == "FAIL") == bool(diverged)
    result = validate(spec, study)
    assert result.best[0].params["controller.c4"] < 500


def test_values_that_break_a_check_across_keys_are_failed_trials(tmp_path):
    # Each bound alone is a valid scenario; together v_min ≥ v_max is not.
    spec = plan_tune(
        short(),
        ["controller.v_min=0:0.9", "controller.v_max=0.5:2"],
        ["position_rmse"],
        trials=10,
        runs_per_trial=2,
        heldout=2,
    )
    trials = run_study(spec, sqlite(tmp_path / "s.db")).get_trials()
    assert len(trials) == 10
    for t in trials:
        bad = t.params["controller.v_min"] >= t.params["controller.v_max"]
        assert (t.state.name == "FAIL") == bad
        assert ("v_min" in t.user_attrs["invalid"]) if bad else "invalid" not in t.user_attrs
    assert any(t.state.name == "FAIL" for t in trials)


def test_best_toml_reproduces_the_heldout_metric_bit_for_bit(tmp_path):
    out = tmp_path / "out"
    result = tune_cli(
        "report",
        *SETS,
        "--param",
        "controller.c1=0.5:5",
        "--param",
        "controller.c4=1:20:log",
        "--objective",
        "position_rmse",
        "--objective",
        "control_effort",
        "--trials",
        "6",
        "--runs-per-trial",
        "2",
        "--heldout",
        "3",
        "--out",
        str(out),
        "--no-figures",
        "--json",
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["sampler"] == "nsga2" and summary["best"]
    first = summary["best"][0]
    run = simulate(load_scenario(str(out / "best.toml")))
    assert run.scenario.sim.seed == first["heldout_first_seed"] == HELDOUT_OFFSET
    metrics = run.metrics()
    for name in ("position_rmse", "control_effort"):
        assert metrics[name] == first["heldout_first"][name]
    for key, value in first["params"].items():
        section, name = key.split(".")
        assert getattr(getattr(run.scenario, section), name) == value
    # The Pareto points are mutually non-dominated.
    points = [
        (p["tuning"]["position_rmse"]["statistic"], p["tuning"]["control_effort"]["statistic"])
        for p in summary["best"]
    ]
    for a in points:
        assert not any(b[0] <= a[0] and b[1] <= a[1] and b != a for b in points)


def test_tune_table_of_the_scenario_gives_the_defaults(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "mine"\n[controller]\nkind = "conventional"\n[sim]\nduration = 3.0\n'
        '[tune]\nparams = ["controller.c1=0.5:5", "controller.c3=1:5"]\n'
        'objectives = ["position_rmse"]\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    result = tune_cli(
        str(path),
        "--param",
        "controller.c3=2:4",
        "--trials",
        "3",
        "--runs-per-trial",
        "2",
        "--heldout",
        "2",
        "--out",
        str(out),
        "--no-figures",
        "--json",
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["params"] == ["controller.c1=0.5:5.0", "controller.c3=2.0:4.0"]
    assert summary["objectives"] == ["position_rmse"]
    # Run again with more trials: the same directory resumes the same study.
    again = tune_cli(
        str(path),
        "--param",
        "controller.c3=2:4",
        "--trials",
        "4",
        "--runs-per-trial",
        "2",
        "--heldout",
        "2",
        "--out",
        str(out),
        "--no-figures",
        "--quiet",
    )
    assert again.exit_code == 0, again.output
    rows = (out / "trials.csv").read_text(encoding="utf-8").splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == ["0", "1", "2", "3"]
    # Another request into the same directory is refused.
    other = tune_cli(str(path), "--trials", "2", "--out", str(out), "--no-figures")
    assert other.exit_code == 2 and "holds the study" in other.output


def test_bad_tune_table_is_a_scenario_error():
    with pytest.raises(InputError, match="tune.params"):
        load_scenario("report", {"tune.params": ["controller.c1=3:1"]})


def test_write_tune_without_a_best_point_removes_an_old_best_toml(tmp_path):
    s = short()
    spec = plan_tune(
        s,
        ["controller.c1=0.5:5"],
        ["position_rmse"],
        constraints=["position_rmse<=0"],
        trials=2,
        runs_per_trial=2,
        heldout=2,
    )
    result = validate(spec, run_study(spec, sqlite(tmp_path / "s.db")))
    assert not result.best and result.best_scenario is None
    (tmp_path / "best.toml").write_text("old", encoding="utf-8")
    write_tune(result, tmp_path, figures=False)
    assert not (tmp_path / "best.toml").exists()
    assert (tmp_path / "trials.csv").is_file()


def test_figures_are_drawn_through_the_plots_module(tmp_path, monkeypatch):
    # Stand-ins for the figures of neurotrack.plots.tune (which test_plots_tune.py checks)
    # record what write_tune asks of it.
    calls: list[str] = []

    def drawer(name):
        def draw(*args):
            calls.append(name)
            if name == "before_after":
                before, after = args
                assert before.scenario.sim.seed == after.scenario.sim.seed == HELDOUT_OFFSET
                assert before.scenario.controller.c1 == 2.0  # the scenario's own gain
            return Figure()

        return draw

    for name in ("history", "pareto", "importances", "before_after"):
        monkeypatch.setattr(io_tune.tune_plots, f"figure_{name}", drawer(name))
    spec = plan_tune(
        short(),
        ["controller.c1=0.5:5", "controller.c3=1:5"],
        ["position_rmse", "control_effort"],
        trials=4,
        runs_per_trial=2,
        heldout=2,
    )
    result = validate(spec, run_study(spec, sqlite(tmp_path / "s.db")))
    write_tune(result, tmp_path / "out", figures=True)
    assert calls == ["history", "pareto", "importances", "before_after"]
    assert sorted(p.name for p in (tmp_path / "out" / "figures").iterdir()) == [
        "before_after.png",
        "history.png",
        "importances.png",
        "pareto.png",
    ]


def test_a_trial_cut_short_is_not_counted_so_the_resumed_study_reruns_it(tmp_path):
    spec = plan_tune(
        short(), ["controller.c1=0.5:5"], ["position_rmse"], trials=3, runs_per_trial=2, heldout=2
    )
    url = sqlite(tmp_path / "s.db")
    run_study(spec, url)
    study = optuna.load_study(study_name=spec.study_name, storage=url)
    cut = study.ask()  # interrupted before its runs ended: FAIL without statistics
    study.tell(cut, state=optuna.trial.TrialState.FAIL)
    study.ask()  # a process that crashed mid-trial: RUNNING for ever
    more = plan_tune(
        short(), ["controller.c1=0.5:5"], ["position_rmse"], trials=5, runs_per_trial=2, heldout=2
    )
    trials = run_study(more, url).get_trials()
    assert [t.number for t in trials] == list(range(7))
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3 + ["FAIL", "RUNNING"] + [
        "COMPLETE"
    ] * 2


def test_a_trial_value_is_the_statistic_of_single_runs_on_the_tuning_seeds(tmp_path):
    # Oracle: each tuning seed simulated alone; cvar90 of 10 values is their maximum.
    s = short(**{"sim.seed": 3})
    spec = plan_tune(
        s,
        ["controller.c1=0.5:5"],
        ["position_rmse"],
        statistic="cvar90",
        trials=2,
        runs_per_trial=10,
        heldout=2,
    )
    study = run_study(spec, sqlite(tmp_path / "s.db"))
    for trial in study.get_trials():
        c1 = trial.params["controller.c1"]
        single = [
            simulate(
                load_scenario("report", {**SHORT, "controller.c1": c1, "sim.seed": int(k)})
            ).metrics()["position_rmse"]
            for k in range(3, 13)
        ]
        assert trial.value == max(single)
