"""Tuned against tuned: every controller of a benchmark tuned with the same budget first.

``neurotrack benchmark --tune-budget N`` gives each controller of the plan one Optuna
study (:mod:`neurotrack.experiments.tune`) with the same request but its own parameters:

- the same budget: ``N`` finished trials of the same sampler (TPE) with the same sampler
  seed;
- the same tuning seeds, ``seed_base + TUNING_OFFSET + 0 … K − 1``, disjoint from the
  benchmark's seeds ``seed_base + 0 … n − 1`` (``n ≤ TUNING_OFFSET``), so the benchmark
  that follows is a held-out evaluation;
- the same objective: the statistic (mean or cvar90) of one metric over every cell of the
  suite and every tuning seed pooled (cell after cell): one set of gains per controller,
  as a robot has, for every trajectory and variant;
- each on its own natural parameters (:data:`NATURAL_PARAMS`, or the suite's
  ``tune_params`` table): the gains of its kinematic law.  The torque law (C4, C5), the
  actuator and the bounds are the suite's for every controller, so every controller is
  tuned on the same plant with the same shared machinery.

:func:`plan_tuning` checks the request and makes each controller's
:class:`~neurotrack.experiments.tune.TuneSpec`; :func:`tune_controllers` runs the studies
and takes each one's best trial; :func:`tuned_plan` gives the benchmark plan with the tuned
scenarios and a record of the tuning that ``benchmark.json`` and ``leaderboard.md`` show.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

from neurotrack.errors import InputError
from neurotrack.experiments.benchmark import PRIMARY_METRIC, BenchmarkPlan
from neurotrack.experiments.tune import (
    InfeasibleError,
    TuneResult,
    TuneSpec,
    assignments,
    plan_tune,
    run_study,
)
from neurotrack.experiments.tune import _optuna as optuna_module
from neurotrack.scenario import SEED_LIMIT, with_overrides

TUNING_OFFSET = 2_000_000
"""The first tuning seed is ``seed_base + TUNING_OFFSET``."""

DEFAULT_RUNS = 8
"""Tuning seeds per trial (K) when not given."""

NATURAL_PARAMS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        # C1 is not used by the bioinspired law: the shunting neuron (51) replaces C1·e_D.
        # B1 = D1 (tied) keeps the law inside its stability argument (eqs. 61-65).
        "bioinspired": (
            "controller.c2=0.1:50:log",
            "controller.c3=0.1:30:log",
            "controller.a1=0.1:20:log",
            "controller.b1,controller.d1=0.2:10:log",
        ),
        "conventional": (
            "controller.c1=0.1:20:log",
            "controller.c2=0.1:50:log",
            "controller.c3=0.1:30:log",
        ),
        "pure_pursuit": (
            "controller.pure_pursuit.lookahead_time=0.2:5:log",
            "controller.pure_pursuit.lookahead_min=0.05:0.6",
            "controller.pure_pursuit.lookahead_max=0.6:3",
            "controller.pure_pursuit.speed_gain=0.1:20:log",
            "controller.pure_pursuit.filter_time=0.01:0.5:log",
        ),
        # An LQR's gain is the same for Q and R scaled together: R's first entry stays 1.
        "lqr": (
            "controller.lqr.q[0]=0.01:100:log",
            "controller.lqr.q[1]=0.01:100:log",
            "controller.lqr.q[2]=0.01:100:log",
            "controller.lqr.r[1]=0.01:100:log",
        ),
        "mpc": (
            "controller.mpc.q[0]=0.01:100:log",
            "controller.mpc.q[1]=0.01:100:log",
            "controller.mpc.q[2]=0.01:100:log",
            "controller.mpc.r[1]=0.01:100:log",
        ),
    }
)
"""Controller kind -> the ranges of its own gains that ``--tune-budget`` tunes
(:func:`neurotrack.experiments.tune.parse_param` syntax); each range holds the kind's
default value."""


class TuningError(InputError):
    """A tuned benchmark that cannot be carried out as asked (exit 2)."""


@dataclass(frozen=True)
class TuningBudget:
    """What every controller's study gets.

    Attributes
    ----------
    trials : int
        Finished trials per controller, ≥ 1.
    runs_per_trial : int
        K tuning seeds, each run in every cell, ≥ 1.
    objective : str
        The metric minimised.
    statistic : str
        ``mean`` or ``cvar90`` of it over the cells × seeds.
    sampler_seed : int
        ≥ 0; the same for every controller.
    """

    trials: int
    runs_per_trial: int = DEFAULT_RUNS
    objective: str = PRIMARY_METRIC
    statistic: str = "mean"
    sampler_seed: int = 0


def natural_params(plan: BenchmarkPlan, label: str) -> tuple[str, ...]:
    """The ranges a controller of the plan is tuned on: the suite's ``tune_params`` for
    its label, else :data:`NATURAL_PARAMS` of its kind.

    Raises
    ------
    TuningError
        A kind with no natural parameters (a Python controller) and no suite entry.
    """
    given = plan.suite.tune_params.get(label)
    if given is not None:
        return tuple(given)
    kind = str(plan.controllers[label].get("controller.kind"))
    if kind not in NATURAL_PARAMS:
        raise TuningError(
            f"controller {label} ({kind}) has no natural parameters to tune; give its "
            f"ranges in the suite's tune_params table, e.g. tune_params.{label} = "
            '["controller.c1=0.1:20:log"]'
        )
    return NATURAL_PARAMS[kind]


def plan_tuning(plan: BenchmarkPlan, budget: TuningBudget) -> dict[str, TuneSpec]:
    """One checked study request per controller of the plan, in the plan's order.

    Raises
    ------
    TuningError
        More benchmark seeds than :data:`TUNING_OFFSET` (the tuning seeds would be among
        them), or as :func:`natural_params`.
    TuneError
        A range a cell refuses, an unknown metric or statistic, a budget < 1 (as
        :func:`neurotrack.experiments.tune.plan_tune`).
    """
    if plan.seeds.size > TUNING_OFFSET:
        raise TuningError(
            f"--seeds must be ≤ {TUNING_OFFSET} with --tune-budget (the tuning seeds start "
            f"at seed_base + {TUNING_OFFSET}; got {plan.seeds.size})"
        )
    first = int(plan.seeds[0]) + TUNING_OFFSET
    if first + budget.runs_per_trial > SEED_LIMIT:
        raise TuningError(
            f"the tuning seeds seed_base + {TUNING_OFFSET} + 0 … {budget.runs_per_trial - 1} "
            f"must stay below 2**62 = {SEED_LIMIT}: lower --seed-base"
        )
    specs = {}
    for label in plan.controller_names:
        cells = [plan.scenario(cell, label) for cell in plan.cell_names]
        specs[label] = plan_tune(
            cells[0],
            natural_params(plan, label),
            [budget.objective],
            statistic=budget.statistic,
            trials=budget.trials,
            runs_per_trial=budget.runs_per_trial,
            sampler="tpe",
            sampler_seed=budget.sampler_seed,
            cells=cells,
            seed_base=first,
            name=f"{plan.suite.name}-{label}",
        )
    return specs


@dataclass(frozen=True)
class TunedController:
    """A controller's study and its best trial.

    Attributes
    ----------
    label : str
    result : TuneResult
        The study (no held-out figures: the benchmark that follows is the held-out run).
    number : int
        The best trial's number.
    values : dict
        Range keys (tied keys joined by commas) -> tuned value.
    overrides : dict
        Every scenario key the tuned values set (tied keys included).
    value : float
        The best trial's objective (its statistic over the tuning seeds and cells).
    """

    label: str
    result: TuneResult
    number: int
    values: dict[str, float | int]
    overrides: dict[str, object]
    value: float


def best_trial(label: str, spec: TuneSpec, study) -> TunedController:
    """The best complete trial of a controller's study.

    Raises
    ------
    InfeasibleError
        No trial is complete (every one diverged or had an undefined metric).
    """
    optuna = optuna_module()
    complete = [
        t
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        if t.values is not None
    ]
    if not complete:
        raise InfeasibleError(
            f"controller {label}: every one of its {len(study.trials)} tuning trials failed "
            "(a run diverged or a metric was undefined); narrow its ranges in the suite's "
            "tune_params"
        )
    best = min(complete, key=lambda t: (t.values[0], t.number))
    return TunedController(
        label,
        TuneResult(spec, study),
        best.number,
        {",".join(p.keys): best.params[p.key] for p in spec.params},
        assignments(spec, best.params),
        float(best.values[0]),
    )


def tune_controllers(
    specs: Mapping[str, TuneSpec],
    storage: str | None,
    on_start: Callable[[str], None] | None = None,
    on_trial: Callable[[Any, Any], None] | None = None,
) -> dict[str, TunedController]:
    """Run every controller's study (one after the other, in this process) and take each
    one's best trial.

    Parameters
    ----------
    specs : mapping of str to TuneSpec
        :func:`plan_tuning`.
    storage : str or None
        One Optuna storage URL for all the studies (each has its own name), or None
        (in memory).
    on_start : callable, optional
        Called with the label as each study starts.
    on_trial : callable, optional
        As for :func:`neurotrack.experiments.tune.run_study`.

    Raises
    ------
    InfeasibleError
        As :func:`best_trial`.
    """
    out = {}
    for label, spec in specs.items():
        if on_start is not None:
            on_start(label)
        study = run_study(spec, storage, on_trial)
        out[label] = best_trial(label, spec, study)
    return out


def tuned_plan(
    plan: BenchmarkPlan, budget: TuningBudget, tuned: Mapping[str, TunedController]
) -> BenchmarkPlan:
    """The plan with each controller's tuned values in every cell, and the tuning's record
    (``plan.tuning``): the budget, the seeds, and per controller its ranges, best trial,
    tuned values and their objective."""
    scenarios = {
        (cell, label): with_overrides(
            plan.scenario(cell, label), tuned[label].overrides, f"tuned {label}"
        )
        for cell in plan.cell_names
        for label in plan.controller_names
    }
    specs = {label: t.result.spec for label, t in tuned.items()}
    first = next(iter(specs.values()))
    record = {
        "trials": budget.trials,
        "runs_per_trial": budget.runs_per_trial,
        "objective": budget.objective,
        "statistic": budget.statistic,
        "sampler": first.sampler,
        "sampler_seed": budget.sampler_seed,
        "tuning_seeds": [int(first.tuning_seeds[0]), int(first.tuning_seeds[-1])],
        "pooled_over": "every cell of the suite, cell after cell, on every tuning seed",
        "controllers": {
            label: {
                "study_name": specs[label].study_name,
                "params": [p.text() for p in specs[label].params],
                "best_trial": t.number,
                "values": t.values,
                "objective_value": t.value,
            }
            for label, t in tuned.items()
        },
    }
    return replace(plan, scenarios=MappingProxyType(scenarios), tuning=MappingProxyType(record))


def describe(budget: TuningBudget, n_cells: int, n_controllers: int) -> str:
    """One line on what the tuning will run."""
    runs = budget.trials * budget.runs_per_trial * n_cells * n_controllers
    return (
        f"tuning {n_controllers} controllers, {budget.trials} trials each of "
        f"{budget.runs_per_trial} seeds × {n_cells} cells ({runs} runs)"
    )
