"""Figures of a tuning study (``neurotrack tune``, an Optuna study over a scenario's gains): the
optimisation history, the Pareto front of two objectives, the parameter importances, and the
scenario's run before and after tuning; :data:`TUNE_FIGURES` and :func:`save_tune_figures`.

=========================  ==========================================================
file stem                  figure
=========================  ==========================================================
history                    objective per trial and the best so far, one axes per
                           objective; failed trials as marks along the bottom
pareto                     two objectives: every trial as a dot, the Pareto front
                           highlighted; infeasible trials marked apart
importances                parameter importances (PED-ANOVA), one axes per objective
before_after               path, position error and v command of the scenario's
                           gains against the tuned gains
=========================  ==========================================================

Everything is drawn from the study's trials with matplotlib's object API (Optuna's own
``optuna.visualization.matplotlib`` draws through pyplot and sets a global style sheet, so it
is not used). Optuna is an optional extra (``neurotrack[tune]``): it is imported inside the
two functions that call into it, and the rest reads only the trials' attributes.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from neurotrack.layout import METRIC_UNITS
from neurotrack.plots.style import DPI, FIGSIZE, REF_COLOUR, run_name, save_figure
from neurotrack.result import Result

BEFORE_LABEL = "before (scenario gains)"
"""Legend label of the run at the scenario's own gains."""
AFTER_LABEL = "after (tuned)"
"""Legend label of the run at the tuned gains."""

_COMPLETE_COLOUR = "C0"
_BEST_COLOUR = "C1"
_INFEASIBLE_COLOUR = "0.6"
_FAILED_COLOUR = "C3"

# Trial states by name, so that reading a study needs no Optuna import here.
_COMPLETE = "COMPLETE"
_FAIL = "FAIL"

_TOKEN = re.compile(r"[A-Za-z0-9_]+")


def _figure(nrows: int = 1, ncols: int = 1, *, height: float | None = None):
    fig = Figure(
        figsize=(FIGSIZE[0], FIGSIZE[1] if height is None else height),
        dpi=DPI,
        layout="constrained",
    )
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.3")


def _state(trial) -> str:
    return trial.state.name


def _maximise(direction) -> bool:
    return direction.name == "MAXIMIZE"


def _spec(study) -> dict:
    spec = study.user_attrs.get("spec")
    return spec if isinstance(spec, dict) else {}


def objective_names(study) -> list[str]:
    """The objectives' names: the study's metric names if set (``Study.set_metric_names``),
    else the objectives of the request ``neurotrack tune`` records in the study's user
    attribute ``spec``, else ``objective 0``, ….

    Parameters
    ----------
    study : optuna.study.Study

    Returns
    -------
    list of str, one per direction of the study
    """
    n = len(study.directions)
    names = study.metric_names
    if names is not None:
        return list(names)
    recorded = _spec(study).get("objectives")
    if isinstance(recorded, list) and len(recorded) == n:
        return [str(name) for name in recorded]
    return [f"objective {i}" for i in range(n)]


def objective_label(name: str) -> str:
    """An axis label for an objective: its name and, when it names a metric of
    :data:`neurotrack.layout.METRIC_UNITS` (``position_rmse``, ``cvar90(position_rmse)``,
    ``position_rmse_mean`` …), that metric's unit in parentheses.
    """
    if name in METRIC_UNITS:
        return f"{name} ({METRIC_UNITS[name]})"
    tokens = _TOKEN.findall(name)
    for token in tokens:
        if token in METRIC_UNITS:
            return f"{name} ({METRIC_UNITS[token]})"
    # A suffixed name (position_rmse_cvar90): the longest metric that starts it.
    starts = [m for m in METRIC_UNITS if any(t.startswith(m + "_") for t in tokens)]
    if starts:
        return f"{name} ({METRIC_UNITS[max(starts, key=len)]})"
    return name


def trial_constraints(trial) -> tuple[float, ...]:
    """A trial's constraint values (feasible when every one is ≤ 0), in the order stored.

    Both of Optuna's storage formats are read: the list under ``system_attrs["constraints"]``
    (samplers' ``constraints_func``) and one ``system_attrs["constraints:<name>"]`` per
    ``Trial.set_constraint``. When neither is there, the list ``neurotrack tune`` keeps in
    ``user_attrs["constraints"]`` (for every sampler, CMA-ES included, which takes no
    ``constraints_func``).

    Parameters
    ----------
    trial : optuna.trial.FrozenTrial

    Returns
    -------
    tuple of float
        Empty when the trial has no constraint.
    """
    attrs = trial.system_attrs
    values = [float(c) for c in attrs.get("constraints") or ()]
    values += [float(v) for k, v in sorted(attrs.items()) if k.startswith("constraints:")]
    if not values:
        values = [float(c) for c in trial.user_attrs.get("constraints") or ()]
    return tuple(values)


def is_feasible(trial) -> bool:
    """Whether every constraint value of ``trial`` is ≤ 0 (true when it has none)."""
    return all(c <= 0.0 for c in trial_constraints(trial))


def _trials_summary(trials) -> str:
    counts: dict[str, int] = {}
    for trial in trials:
        counts[_state(trial).lower()] = counts.get(_state(trial).lower(), 0) + 1
    parts = ", ".join(f"{n} {state}" for state, n in sorted(counts.items()))
    n = len(trials)
    return f"{n} trial{'s' if n != 1 else ''}" + (f": {parts}" if parts else "")


def _study_tag(study) -> str:
    statistic = _spec(study).get("statistic")
    return f"[{study.study_name}" + (f", {statistic} over the seeds]" if statistic else "]")


def best_so_far(values: ArrayLike, maximise: bool = False) -> np.ndarray:
    """The running best of ``values`` (minimum, or maximum when ``maximise``), elementwise."""
    values = np.asarray(values, dtype=float)
    return np.maximum.accumulate(values) if maximise else np.minimum.accumulate(values)


def figure_history(study) -> Figure:
    """Optimisation history: the objective of every completed trial against its number, and
    the best value so far; one stacked axes per objective.

    Artists of each axes, in this order: the completed trials' values (one ``Line2D`` of
    markers, label ``trials``), the best so far over the feasible completed trials (a
    ``steps-post`` line, label ``best so far``); when constraints exist, the infeasible
    trials (label ``infeasible``); when trials failed, a ``|`` mark per failed trial along
    the bottom of the axes (label ``failed``, y in axes coordinates). An objective that is
    maximised has its best so far as a running maximum. With several objectives each axes'
    best so far is that objective's alone.

    Parameters
    ----------
    study : optuna.study.Study

    Returns
    -------
    matplotlib.figure.Figure
    """
    trials = study.get_trials(deepcopy=False)
    names = objective_names(study)
    fig, axes = _figure(len(names), height=FIGSIZE[1] if len(names) == 1 else 2.6 * len(names))
    for ax in axes[1:]:
        ax.sharex(axes[0])
    complete = [t for t in trials if _state(t) == _COMPLETE]
    failed = np.array([t.number for t in trials if _state(t) == _FAIL], dtype=float)
    constrained = any(trial_constraints(t) for t in complete)
    for i, (ax, name, direction) in enumerate(zip(axes, names, study.directions, strict=True)):
        ax.set_ylabel(objective_label(name), fontsize="small")
        if not complete:
            _note(ax, "no completed trial")
        else:
            feasible = [t for t in complete if is_feasible(t)]
            ok = [t for t in complete if not constrained or is_feasible(t)]
            numbers = np.array([t.number for t in ok], dtype=float)
            values = np.array([t.values[i] for t in ok], dtype=float)
            ax.plot(
                numbers, values, ls="none", marker="o", ms=4, color=_COMPLETE_COLOUR, label="trials"
            )
            if feasible:
                xs = np.array([t.number for t in feasible], dtype=float)
                best = best_so_far([t.values[i] for t in feasible], _maximise(direction))
                ax.plot(
                    xs,
                    best,
                    drawstyle="steps-post",
                    color=_BEST_COLOUR,
                    lw=1.5,
                    label="best so far",
                )
            if constrained:
                bad = [t for t in complete if not is_feasible(t)]
                ax.plot(
                    np.array([t.number for t in bad], dtype=float),
                    np.array([t.values[i] for t in bad], dtype=float),
                    ls="none",
                    marker="x",
                    ms=4,
                    color=_INFEASIBLE_COLOUR,
                    label="infeasible",
                )
        if failed.size:
            ax.plot(
                failed,
                np.full(failed.size, 0.02),
                ls="none",
                marker="|",
                ms=8,
                color=_FAILED_COLOUR,
                transform=ax.get_xaxis_transform(),
                label="failed",
            )
        if ax.get_lines():
            ax.legend(loc="best", fontsize="x-small")
        ax.tick_params(labelsize="small")
    axes[-1].set_xlabel("trial number")
    goal = ", ".join(d.name.lower() for d in study.directions)
    fig.suptitle(
        f"Optimisation history ({goal}), {_trials_summary(trials)}  {_study_tag(study)}",
        fontsize="medium",
    )
    return fig


def figure_histories(studies: Mapping[str, Any]) -> Figure:
    """The best value so far of several one-objective studies against the trial number,
    one line per study (a tuned benchmark's controllers, each with the same budget).

    Artists, in the order of ``studies``: one ``steps-post`` line per study with a
    complete trial, labelled with its key; a study without one is named in a note.  The
    y axis is logarithmic when every value is positive.

    Parameters
    ----------
    studies : mapping of str to optuna.study.Study
        Label -> a study of one objective (the same objective for all: the first study's
        names the y axis).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure()
    ax = axes[0]
    empty = []
    name = ""
    lowest = np.inf
    for label, study in studies.items():
        name = name or objective_names(study)[0]
        complete = [t for t in study.get_trials(deepcopy=False) if _state(t) == _COMPLETE]
        if not complete:
            empty.append(label)
            continue
        xs = np.array([t.number for t in complete], dtype=float)
        best = best_so_far([t.values[0] for t in complete], _maximise(study.directions[0]))
        ax.plot(xs, best, drawstyle="steps-post", lw=1.5, label=label)
        lowest = min(lowest, float(np.min(best)))
    if lowest > 0 and np.isfinite(lowest):
        # The first trials are often ten times the best: a log axis keeps the end readable.
        ax.set_yscale("log")
    if empty:
        _note(ax, f"no completed trial: {', '.join(empty)}")
    ax.set_ylabel(f"best so far: {objective_label(name)}" if name else "", fontsize="small")
    ax.set_xlabel("trial number")
    if ax.get_lines():
        ax.legend(loc="best", fontsize="x-small")
    ax.tick_params(labelsize="small")
    fig.suptitle("Tuning of each controller, the same budget", fontsize="medium")
    return fig


def _objective_index(study, objective: int | str) -> int:
    names = objective_names(study)
    if isinstance(objective, str):
        if objective not in names:
            raise ValueError(f"unknown objective {objective!r}; the study has {names}")
        return names.index(objective)
    if not 0 <= int(objective) < len(names):
        raise ValueError(f"objective index {objective} out of range for {len(names)} objectives")
    return int(objective)


def pareto_front_2d(points: np.ndarray, maximise: Sequence[bool] = (False, False)) -> np.ndarray:
    """Mask of the non-dominated rows of ``points`` (n, 2): no other row is at least as good
    in both columns and better in one. Equal rows are all kept."""
    p = np.asarray(points, dtype=float) * np.where(np.asarray(maximise), -1.0, 1.0)
    keep = np.ones(len(p), dtype=bool)
    for k in range(len(p)):
        dominated = np.all(p <= p[k], axis=1) & np.any(p < p[k], axis=1)
        keep[k] = not dominated.any()
    return keep


def figure_pareto(study, objectives: Sequence[int | str] | None = None) -> Figure:
    """The Pareto front of two objectives: every completed trial as a dot, the front
    highlighted.

    Artists, in this order: the feasible completed trials (markers, label ``trials``), when
    constraints exist the infeasible ones (``x``, label ``infeasible``), then the front
    (larger markers joined by a staircase, label ``Pareto front``): the non-dominated
    feasible completed trials in the two objectives drawn (:func:`pareto_front_2d`). For a
    two-objective study that is :attr:`optuna.study.Study.best_trials`; with more
    objectives, the front of the two drawn.

    Parameters
    ----------
    study : optuna.study.Study
        At least two objectives.
    objectives : pair of int or str, optional
        The objectives on x and y, by index or metric name; default the first two.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Fewer than two objectives, or not two distinct known objectives.
    """
    names = objective_names(study)
    if len(names) < 2:
        raise ValueError("a Pareto front needs a study of two or more objectives")
    pair = (0, 1) if objectives is None else tuple(_objective_index(study, o) for o in objectives)
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ValueError(f"give two distinct objectives, not {objectives!r}")
    ix, iy = pair
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if _state(t) == _COMPLETE]
    constrained = any(trial_constraints(t) for t in complete)
    feasible = [t for t in complete if is_feasible(t)]
    xy = np.array([[t.values[ix], t.values[iy]] for t in feasible], dtype=float)
    maximise = [_maximise(study.directions[ix]), _maximise(study.directions[iy])]
    mask = pareto_front_2d(xy.reshape(-1, 2), maximise)
    front = [t for t, on in zip(feasible, mask, strict=True) if on]

    def xy_of(ts):
        return (
            np.array([t.values[ix] for t in ts], dtype=float),
            np.array([t.values[iy] for t in ts], dtype=float),
        )

    fig, (ax,) = _figure()
    if not complete:
        _note(ax, "no completed trial")
    else:
        ax.plot(
            *xy_of(feasible),
            ls="none",
            marker="o",
            ms=4,
            color=_COMPLETE_COLOUR,
            alpha=0.6,
            label="trials",
        )
        if constrained:
            ax.plot(
                *xy_of([t for t in complete if not is_feasible(t)]),
                ls="none",
                marker="x",
                ms=5,
                color=_INFEASIBLE_COLOUR,
                label="infeasible",
            )
        fx, fy = xy_of(front)
        order = np.lexsort((fy, fx))
        ax.plot(
            fx[order],
            fy[order],
            drawstyle="steps-post",
            marker="o",
            ms=6,
            lw=1.0,
            color=_BEST_COLOUR,
            label="Pareto front",
        )
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(objective_label(names[ix]))
    ax.set_ylabel(objective_label(names[iy]))
    ax.set_title(
        f"Pareto front, {len(front)} of {_trials_summary(trials)}  {_study_tag(study)}",
        fontsize="medium",
    )
    return fig


def param_importances(study, evaluator=None) -> list[dict[str, float]]:
    """The parameters' importances for each objective, each summing to 1, most important first.

    Parameters
    ----------
    study : optuna.study.Study
    evaluator : optuna.importance.BaseImportanceEvaluator, optional
        Default :class:`optuna.importance.PedAnovaImportanceEvaluator`, which has no random
        part (fANOVA needs scikit-learn and a seed: pass
        ``FanovaImportanceEvaluator(seed=0)`` to use it).

    Returns
    -------
    list of dict, one per objective
        Parameter name -> importance in [0, 1]. A study over one parameter gives ``{name:
        1.0}``; fewer than two completed trials give ``{}``.
    """
    # Optuna is the optional extra neurotrack[tune]: only a tuning study needs it.
    import optuna

    if evaluator is None:
        evaluator = optuna.importance.PedAnovaImportanceEvaluator()
    complete = [t for t in study.get_trials(deepcopy=False) if _state(t) == _COMPLETE]
    params = sorted({p for t in complete for p in t.params})
    out: list[dict[str, float]] = []
    for i, direction in enumerate(study.directions):
        if len(complete) < 2 or not params:
            out.append({})
            continue
        sign = -1.0 if _maximise(direction) else 1.0

        def target(t, i=i, sign=sign):
            return sign * t.values[i]

        with warnings.catch_warnings():
            # PED-ANOVA warns that a target is minimised whenever one is given; ours is, by
            # the sign above.
            warnings.simplefilter("ignore", UserWarning)
            raw = optuna.importance.get_param_importances(study, evaluator=evaluator, target=target)
        total = float(sum(raw.values()))
        # Renormalised here because an evaluator's own normalisation leaves all zeros when no
        # parameter separates the good trials from the rest (then every share is equal).
        if total > 0:
            imp = {k: float(v) / total for k, v in raw.items()}
        else:
            imp = {k: 1.0 / len(raw) for k in raw}
        out.append(dict(sorted(imp.items(), key=lambda kv: (-kv[1], kv[0]))))
    return out


def figure_importances(study, evaluator=None) -> Figure:
    """Parameter importances (:func:`param_importances`), one axes per objective: a
    horizontal bar per parameter, the most important at the top, its value written beside.

    Each axes holds its bars (one ``Rectangle`` patch per parameter, in the order of
    :func:`param_importances`, y labels the parameter names); an objective with fewer than
    two completed trials holds a note instead.

    Parameters
    ----------
    study : optuna.study.Study
    evaluator : optuna.importance.BaseImportanceEvaluator, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    importances = param_importances(study, evaluator)
    names = objective_names(study)
    fig, axes = _figure(1, len(names))
    for ax, name, imp in zip(axes, names, importances, strict=True):
        ax.grid(False)
        ax.grid(True, axis="x", alpha=0.3)
        ax.set_title(objective_label(name), fontsize="small")
        if not imp:
            _note(ax, "too few completed trials")
            continue
        keys = list(imp)
        values = np.array([imp[k] for k in keys])
        ypos = np.arange(len(keys))[::-1]
        ax.barh(ypos, values, color=_COMPLETE_COLOUR, height=0.6)
        ax.set_yticks(ypos, keys, fontsize="small")
        for y, v in zip(ypos, values, strict=True):
            ax.text(v, y, f" {v:.2f}", va="center", fontsize="x-small")
        ax.set_xlim(0.0, 1.15)
        ax.set_xlabel("importance (fraction of 1)", fontsize="small")
        ax.tick_params(labelsize="small")
    fig.suptitle(
        f"Parameter importances, {_trials_summary(study.get_trials(deepcopy=False))}"
        f"  {_study_tag(study)}",
        fontsize="medium",
    )
    return fig


def _rmse_tag(res: Result) -> str:
    value = res.metrics().get("position_rmse")
    return "" if value is None else f", position RMSE {value:.3g} m"


def figure_before_after(before: Result, after: Result) -> Figure:
    """The scenario's run at its own gains against the run at the tuned gains.

    Three axes (``fig.axes`` in this order): the true paths with the reference (left, equal
    aspect; lines: reference from ``before``, then before, then after), the position
    tracking error √(e_D² + e_L²) (m) against t (before, after), and the velocity command
    v_r (m/s) against t (before, after: the start-up jump shows here). The runs are labelled
    :data:`BEFORE_LABEL` and :data:`AFTER_LABEL`, each legend entry with its position RMSE.

    Parameters
    ----------
    before, after : neurotrack.result.Result
        Runs of the same scenario (the same seed, so the difference is the gains).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(FIGSIZE[0] * 1.3, FIGSIZE[1] * 1.2), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axd = fig.subplot_mosaic([["path", "error"], ["path", "v_cmd"]])
    path_ax, err_ax, v_ax = axd["path"], axd["error"], axd["v_cmd"]
    v_ax.sharex(err_ax)
    for ax in (path_ax, err_ax, v_ax):
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize="small")
    runs = ((BEFORE_LABEL, before, "C0", "--"), (AFTER_LABEL, after, "C1", "-"))
    path_ax.plot(
        before["x_ref"], before["y_ref"], color=REF_COLOUR, lw=3.0, alpha=0.6, label="reference"
    )
    for label, res, colour, ls in runs:
        path_ax.plot(res["x"], res["y"], color=colour, ls=ls, lw=1.3, label=label)
        err_ax.plot(
            res.t,
            np.hypot(res["e_d"], res["e_l"]),
            color=colour,
            ls=ls,
            lw=1.2,
            label=label + _rmse_tag(res),
        )
        v_ax.plot(res.t, res["v_cmd"], color=colour, ls=ls, lw=1.2, label=label)
    path_ax.set_aspect("equal", adjustable="datalim")
    path_ax.set_xlabel("x (m)")
    path_ax.set_ylabel("y (m)")
    path_ax.set_title("True paths", fontsize="small")
    path_ax.legend(loc="best", fontsize="x-small")
    err_ax.set_ylabel("position error (m)", fontsize="small")
    err_ax.set_title("Position tracking error √(e_D² + e_L²)", fontsize="small")
    err_ax.legend(loc="best", fontsize="x-small")
    err_ax.tick_params(labelbottom=False)
    v_ax.set_ylabel("$v_r$ (m/s)", fontsize="small")
    v_ax.set_xlabel("t (s)")
    v_ax.set_title("Velocity command", fontsize="small")
    fig.suptitle(f"Before and after tuning  [{run_name(before)}]", fontsize="medium")
    return fig


TUNE_FIGURES: Mapping[str, Callable[..., Figure]] = MappingProxyType(
    {
        "history": figure_history,
        "pareto": figure_pareto,
        "importances": figure_importances,
        "before_after": figure_before_after,
    }
)
"""File stem -> figure function (the first three take the study, the last two Results)."""


def _trial_params(study) -> set[str]:
    return {name for t in study.get_trials(deepcopy=False) for name in t.params}


def save_tune_figures(
    study,
    out_dir: str | os.PathLike,
    *,
    before: Result | None = None,
    after: Result | None = None,
) -> list[Path]:
    """Write the figures of a tuning study as ``out_dir/<stem>.png`` (atomically): the
    one implementation, which ``neurotrack tune`` uses for ``OUT/figures``.

    ``history`` always; ``pareto`` when the study has two or more objectives (its first
    two); ``importances`` when the trials draw two or more parameters (one parameter has
    all the importance); ``before_after`` when both runs are given.  ``out_dir`` is
    created if needed.

    Returns
    -------
    list of Path
        The files written, in the order of :data:`TUNE_FIGURES`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs: list[tuple[str, Callable[[], Figure]]] = [("history", lambda: figure_history(study))]
    if len(study.directions) >= 2:
        jobs.append(("pareto", lambda: figure_pareto(study)))
    if len(_trial_params(study)) >= 2:
        jobs.append(("importances", lambda: figure_importances(study)))
    if before is not None and after is not None:
        jobs.append(("before_after", lambda: figure_before_after(before, after)))
    paths = []
    for stem, build in jobs:
        fig = build()
        try:
            paths.append(save_figure(fig, out / f"{stem}.png"))
        finally:
            fig.clear()
    return paths
