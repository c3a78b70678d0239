"""Figures of a tuning study: each draws the study's own trials (or the two runs' own data).
The checks read the artists back and compare them with figures computed here independently
(the running best, the non-dominated set, the importances' order), never the pixels."""

from __future__ import annotations

import math
import warnings

import numpy as np
import optuna
import pytest
from matplotlib.figure import Figure

import neurotrack as nt
from neurotrack.plots import tune
from neurotrack.plots.style import save_figure

optuna.logging.set_verbosity(optuna.logging.WARNING)

N_TRIALS = 20
FAILED = (3, 11)
"""Trial numbers made to fail (an exception in the objective: Optuna records FAIL)."""


def _objective(trial: optuna.Trial) -> float:
    x = trial.suggest_float("x", -5.0, 5.0)
    y = trial.suggest_float("y", -5.0, 5.0)
    if trial.number in FAILED:
        raise RuntimeError("diverged")
    # y weighted small, so x is the parameter that matters most.
    return (x - 2.0) ** 2 + 0.05 * y**2


def _study(objective, n_trials=N_TRIALS, directions=("minimize",), sampler=None, names=None):
    study = optuna.create_study(
        storage=optuna.storages.InMemoryStorage(),
        sampler=sampler or optuna.samplers.TPESampler(seed=0),
        directions=list(directions),
        study_name="test-study",
    )
    if names is not None:
        with warnings.catch_warnings():
            # set_metric_names is marked experimental; the CLI names its objectives with it.
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(list(names))
    study.optimize(objective, n_trials=n_trials, catch=(RuntimeError,))
    return study


@pytest.fixture(scope="module")
def single():
    return _study(_objective, names=["position_rmse"])


def _two_objectives(trial: optuna.Trial):
    x = trial.suggest_float("x", 0.0, 1.0)
    y = trial.suggest_float("y", 0.0, 1.0)
    if trial.number in FAILED:
        raise RuntimeError("diverged")
    return x + 0.1 * y, (1.0 - x) ** 2 + 0.1 * y


@pytest.fixture(scope="module")
def pareto():
    return _study(
        _two_objectives,
        n_trials=30,
        directions=("minimize", "minimize"),
        sampler=optuna.samplers.NSGAIISampler(seed=0, population_size=10),
        names=["position_rmse", "control_effort"],
    )


def _constrained_objectives(trial: optuna.Trial):
    f1, f2 = _two_objectives(trial)
    # Feasible when the first objective is at most 0.5: a Pareto point beyond is excluded.
    trial.set_constraint("position_rmse<=0.5", f1 - 0.5)
    return f1, f2


@pytest.fixture(scope="module")
def constrained():
    return _study(
        _constrained_objectives,
        n_trials=30,
        directions=("minimize", "minimize"),
        sampler=optuna.samplers.RandomSampler(seed=1),
    )


def _complete(study):
    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def _line(ax, label: str):
    matches = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(matches) == 1, [ln.get_label() for ln in ax.get_lines()]
    return matches[0]


def _xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def _non_dominated(points: np.ndarray) -> set[int]:
    """Indices of the rows of ``points`` (minimised) no other row dominates, by brute force."""
    keep = set()
    for i, p in enumerate(points):
        if not any(
            all(q[k] <= p[k] for k in range(2)) and any(q[k] < p[k] for k in range(2))
            for j, q in enumerate(points)
            if j != i
        ):
            keep.add(i)
    return keep


def _png(fig: Figure, path) -> bytes:
    save_figure(fig, path)
    return path.read_bytes()


# ---------------------------------------------------------------- history


def test_history_best_so_far_is_the_running_minimum_of_completed_values(single):
    fig = tune.figure_history(single)
    (ax,) = fig.axes
    complete = _complete(single)
    assert len(complete) == N_TRIALS - len(FAILED)
    numbers = np.array([t.number for t in complete], float)
    values = np.array([t.value for t in complete])
    tx, ty = _xy(_line(ax, "trials"))
    np.testing.assert_array_equal(tx, numbers)
    np.testing.assert_array_equal(ty, values)
    bx, by = _xy(_line(ax, "best so far"))
    np.testing.assert_array_equal(bx, numbers)
    np.testing.assert_array_equal(by, np.minimum.accumulate(values))
    assert np.all(np.diff(by) <= 0)
    assert by[-1] == single.best_value


def test_history_marks_each_failed_trial(single):
    (ax,) = tune.figure_history(single).axes
    fx, _ = _xy(_line(ax, "failed"))
    np.testing.assert_array_equal(fx, np.array(FAILED, float))


def test_history_title_counts_states_and_axis_has_the_metric_unit(single):
    fig = tune.figure_history(single)
    title = fig.get_suptitle()
    assert f"{N_TRIALS} trials" in title
    assert f"{N_TRIALS - len(FAILED)} complete" in title
    assert f"{len(FAILED)} fail" in title
    assert fig.axes[0].get_ylabel() == "position_rmse (m)"


def test_history_of_a_maximised_objective_is_a_running_maximum():
    study = _study(lambda t: -((t.suggest_float("x", -1.0, 1.0)) ** 2), directions=("maximize",))
    (ax,) = tune.figure_history(study).axes
    values = np.array([t.value for t in _complete(study)])
    _, by = _xy(_line(ax, "best so far"))
    np.testing.assert_array_equal(by, np.maximum.accumulate(values))


def test_history_has_one_axes_per_objective(pareto):
    fig = tune.figure_history(pareto)
    assert len(fig.axes) == 2
    complete = _complete(pareto)
    for i, ax in enumerate(fig.axes):
        values = np.array([t.values[i] for t in complete])
        np.testing.assert_array_equal(
            _xy(_line(ax, "best so far"))[1], np.minimum.accumulate(values)
        )
    assert [ax.get_ylabel() for ax in fig.axes] == ["position_rmse (m)", "control_effort (N²·m²·s)"]


def test_history_with_constraints_takes_the_best_over_feasible_trials_only(constrained):
    ax = tune.figure_history(constrained).axes[0]
    complete = _complete(constrained)
    feasible = [t for t in complete if t.values[0] <= 0.5]
    bx, by = _xy(_line(ax, "best so far"))
    np.testing.assert_array_equal(bx, [t.number for t in feasible])
    np.testing.assert_array_equal(by, np.minimum.accumulate([t.values[0] for t in feasible]))
    ix, _ = _xy(_line(ax, "infeasible"))
    np.testing.assert_array_equal(ix, [t.number for t in complete if t.values[0] > 0.5])


def test_history_of_a_study_with_no_completed_trial_holds_a_note():
    def always_fails(trial):
        trial.suggest_float("x", 0.0, 1.0)
        raise RuntimeError("diverged")

    study = _study(always_fails, n_trials=3)
    (ax,) = tune.figure_history(study).axes
    assert any("no completed trial" in t.get_text() for t in ax.texts)
    assert [ln.get_label() for ln in ax.get_lines()] == ["failed"]


# ---------------------------------------------------------------- Pareto front


def test_pareto_highlight_is_exactly_the_non_dominated_points(pareto):
    fig = tune.figure_pareto(pareto)
    (ax,) = fig.axes
    complete = _complete(pareto)
    points = np.array([t.values for t in complete])
    # A list, not a set: a sampler may propose one point twice, and both copies are on the front.
    expected = sorted(tuple(points[i]) for i in _non_dominated(points))
    fx, fy = _xy(_line(ax, "Pareto front"))
    assert sorted(zip(fx, fy, strict=True)) == expected
    assert len(pareto.best_trials) == len(expected) < len(complete)
    best = sorted(tuple(t.values) for t in pareto.best_trials)
    assert sorted(zip(fx, fy, strict=True)) == best
    # Every completed trial is a dot; failed ones are not.
    tx, ty = _xy(_line(ax, "trials"))
    assert sorted(zip(tx, ty, strict=True)) == sorted(map(tuple, points))
    assert ax.get_xlabel() == "position_rmse (m)"
    assert ax.get_ylabel() == "control_effort (N²·m²·s)"


def test_pareto_with_constraints_marks_infeasible_and_fronts_only_the_feasible(constrained):
    (ax,) = tune.figure_pareto(constrained).axes
    complete = _complete(constrained)
    feasible = [t for t in complete if t.values[0] <= 0.5]
    infeasible = [t for t in complete if t.values[0] > 0.5]
    assert feasible and infeasible
    ix, _ = _xy(_line(ax, "infeasible"))
    assert sorted(ix) == sorted(t.values[0] for t in infeasible)
    tx, _ = _xy(_line(ax, "trials"))
    assert sorted(tx) == sorted(t.values[0] for t in feasible)
    points = np.array([t.values for t in feasible])
    expected = sorted(tuple(points[i]) for i in _non_dominated(points))
    fx, fy = _xy(_line(ax, "Pareto front"))
    assert sorted(zip(fx, fy, strict=True)) == expected
    assert ax.get_xlabel() == "objective 0"
    # Optuna's own front of a constrained study is over the feasible trials too.
    assert sorted(zip(fx, fy, strict=True)) == sorted(
        tuple(t.values) for t in constrained.best_trials
    )


def test_neurotrack_tune_records_are_read_names_statistic_and_constraints():
    """``neurotrack tune`` records its request in the user attribute ``spec`` and each trial's
    constraint values in ``user_attrs["constraints"]`` (CMA-ES takes no constraints_func)."""

    def objective(trial):
        x = trial.suggest_float("x", 0.0, 1.0)
        trial.set_user_attr("constraints", [x - 0.5])
        return (x - 0.8) ** 2

    study = optuna.create_study(
        storage=optuna.storages.InMemoryStorage(),
        sampler=optuna.samplers.RandomSampler(seed=2),
        study_name="report-abc",
    )
    study.set_user_attr("spec", {"objectives": ["peak_torque"], "statistic": "cvar90"})
    study.optimize(objective, n_trials=12)
    fig = tune.figure_history(study)
    (ax,) = fig.axes
    assert ax.get_ylabel() == "peak_torque (N·m)"
    assert "cvar90 over the seeds" in fig.get_suptitle()
    feasible = [t for t in _complete(study) if t.params["x"] <= 0.5]
    _, by = _xy(_line(ax, "best so far"))
    np.testing.assert_array_equal(by, np.minimum.accumulate([t.value for t in feasible]))
    assert len(_xy(_line(ax, "infeasible"))[0]) == len(_complete(study)) - len(feasible)


def test_pareto_of_two_objectives_chosen_from_three():
    def three(trial):
        x = trial.suggest_float("x", 0.0, 1.0)
        return x, 1.0 - x, x * x

    study = _study(three, directions=("minimize",) * 3)
    (ax,) = tune.figure_pareto(study, objectives=(0, 2)).axes
    points = np.array([[t.values[0], t.values[2]] for t in _complete(study)])
    expected = sorted(tuple(points[i]) for i in _non_dominated(points))
    fx, fy = _xy(_line(ax, "Pareto front"))
    assert sorted(zip(fx, fy, strict=True)) == expected


def test_pareto_refuses_a_single_objective_or_a_bad_pair(single, pareto):
    with pytest.raises(ValueError, match="two or more objectives"):
        tune.figure_pareto(single)
    with pytest.raises(ValueError, match="distinct"):
        tune.figure_pareto(pareto, objectives=(1, 1))
    with pytest.raises(ValueError, match="unknown objective"):
        tune.figure_pareto(pareto, objectives=("position_rmse", "peak_torque"))


# ---------------------------------------------------------------- importances


def _bars(ax) -> list[tuple[str, float]]:
    """(parameter, importance) of each bar, top to bottom, read from the patches and ticks."""
    names = {float(y): lab.get_text() for y, lab in zip(ax.get_yticks(), ax.get_yticklabels())}
    bars = [(p.get_y() + p.get_height() / 2, p.get_width()) for p in ax.patches]
    return [(names[float(round(y))], w) for y, w in sorted(bars, reverse=True)]


def test_importances_sum_to_one_and_x_is_first(single):
    (ax,) = tune.figure_importances(single).axes
    bars = _bars(ax)
    assert bars[0][0] == "x"
    assert sorted(name for name, _ in bars) == ["x", "y"]
    widths = [w for _, w in bars]
    assert math.isclose(sum(widths), 1.0, rel_tol=1e-12)
    assert widths == sorted(widths, reverse=True)
    (imp,) = tune.param_importances(single)
    assert list(imp.items()) == bars


def test_importances_of_one_parameter_is_one_bar_of_one():
    study = _study(lambda t: (t.suggest_float("x", -5.0, 5.0) - 2.0) ** 2)
    (ax,) = tune.figure_importances(study).axes
    assert _bars(ax) == [("x", 1.0)]


def test_importances_one_axes_per_objective(pareto):
    fig = tune.figure_importances(pareto)
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert math.isclose(sum(p.get_width() for p in ax.patches), 1.0, rel_tol=1e-12)
    # The first objective is x + 0.1 y: x matters most.
    assert _bars(fig.axes[0])[0][0] == "x"


def test_importances_are_deterministic(single):
    assert tune.param_importances(single) == tune.param_importances(single)


# ---------------------------------------------------------------- before / after


@pytest.fixture(scope="module")
def before_after():
    overrides = {"sim.duration": 2.0, "sim.mode": "kinematic", "estimator.kind": "oracle"}
    before = nt.simulate(nt.load_scenario("report", overrides=overrides))
    after = nt.simulate(nt.load_scenario("report", overrides={**overrides, "controller.c2": 20.0}))
    return before, after


def test_before_after_draws_both_runs(before_after):
    before, after = before_after
    fig = tune.figure_before_after(before, after)
    path_ax, err_ax, v_ax = fig.axes
    for label, res in ((tune.BEFORE_LABEL, before), (tune.AFTER_LABEL, after)):
        px, py = _xy(_line(path_ax, label))
        np.testing.assert_array_equal(px, res["x"])
        np.testing.assert_array_equal(py, res["y"])
        (err,) = [ln for ln in err_ax.get_lines() if ln.get_label().startswith(label)]
        np.testing.assert_array_equal(_xy(err)[0], res.t)
        np.testing.assert_array_equal(_xy(err)[1], np.hypot(res["e_d"], res["e_l"]))
        rmse = res.metrics()["position_rmse"]
        assert f"position RMSE {rmse:.3g} m" in err.get_label()
        vx, vy = _xy(_line(v_ax, label))
        np.testing.assert_array_equal(vy, res["v_cmd"])
    rx, _ = _xy(_line(path_ax, "reference"))
    np.testing.assert_array_equal(rx, before["x_ref"])
    # The gains differ, so the runs do: the figure is not one run drawn twice.
    assert not np.array_equal(before["x"], after["x"])
    assert err_ax.get_ylabel() == "position error (m)"
    assert v_ax.get_ylabel() == "$v_r$ (m/s)"
    assert "report" in fig.get_suptitle()


# ---------------------------------------------------------------- files


def test_drawing_twice_gives_the_same_png(tmp_path, single, pareto, before_after):
    builders = [
        lambda: tune.figure_history(single),
        lambda: tune.figure_pareto(pareto),
        lambda: tune.figure_importances(single),
        lambda: tune.figure_before_after(*before_after),
    ]
    for k, build in enumerate(builders):
        first = _png(build(), tmp_path / f"a{k}.png")
        second = _png(build(), tmp_path / f"b{k}.png")
        assert first.startswith(b"\x89PNG\r\n\x1a\n")
        assert first == second, k


def test_save_tune_figures_writes_what_applies(tmp_path, single, pareto, before_after):
    one = tune.save_tune_figures(single, tmp_path / "one")
    assert [p.name for p in one] == ["history.png", "importances.png"]
    two = tune.save_tune_figures(
        pareto, tmp_path / "two", before=before_after[0], after=before_after[1]
    )
    assert [p.name for p in two] == [f"{stem}.png" for stem in tune.TUNE_FIGURES]
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(p.name for p in two)


def test_histories_draw_each_studys_running_best_in_order(single):
    shifted = _study(lambda t: _objective(t) + 1.0, names=["position_rmse"])
    empty = optuna.create_study(storage=optuna.storages.InMemoryStorage())
    fig = tune.figure_histories({"a": single, "b": shifted, "none": empty})
    ax = fig.axes[0]
    assert [ln.get_label() for ln in ax.get_lines()] == ["a", "b"]
    for study, label in ((single, "a"), (shifted, "b")):
        complete = _complete(study)
        x, y = _xy(_line(ax, label))
        np.testing.assert_array_equal(x, [t.number for t in complete])
        np.testing.assert_array_equal(y, np.minimum.accumulate([t.value for t in complete]))
    assert ax.get_yscale() == "log"
    assert any("no completed trial: none" in t.get_text() for t in ax.texts)
