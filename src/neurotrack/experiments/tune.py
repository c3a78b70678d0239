"""Fair tuning: a controller's gains tuned over its Monte Carlo distribution with Optuna.

A study (:func:`run_study`) draws parameter sets from ranges (:class:`ParamRange`); each
trial applies its set to the scenario (:func:`neurotrack.scenario.with_overrides`) and runs
it on the same K *tuning seeds* ``sim.seed + 0 … K − 1`` (common random numbers) through
:func:`neurotrack.batch.simulate_batch`.  Its value per objective is a statistic of the
metric over the seeds (:func:`statistic`): the mean, or the conditional value at risk at
90 % (the mean of the worst 10 % of the seeds, at least one).  Every objective is
minimised.  A trial with a diverged run, a non-finite statistic, or values that together
break a check of the scenario (``v_min < v_max``) is a *failed* trial (Optuna's state
FAIL), never a crash of the study.

Constraints (``peak_torque<=15``, :class:`Constraint`) take the same statistic of their
metric (with cvar90, over the tail that can break the bound: the largest values for ``<=``,
the smallest for ``>=``) and reach the sampler through Optuna's constraint support
(``Trial.set_constraint`` in Optuna 5, ``constraints_func`` in Optuna 4): TPE, GP and
NSGA-II prefer the feasible trials.  The value ``statistic − bound`` (``<=``) or
``bound − statistic`` (``>=``) is stored in the trial's user attributes; ≤ 0 is feasible.

After the study, :func:`validate` re-runs the best trial (one objective) or every point of
the Pareto front of the feasible trials (two or more) on *held-out seeds*
``sim.seed + 1 000 000 + 0 … N − 1``, disjoint from the tuning seeds, and gives the tuning
and the held-out figures with 95 % t intervals side by side, so over-fitting shows.

Determinism: the sampler of trial n is seeded with a function of the sampler seed and n
(:func:`trial_seed`), so the same command in one process gives the same study, trial for
trial, bit for bit; several processes on one storage each see the trials already in it.

Several processes or machines: every process that runs the same request on the same
storage works on the same study (the study's name is a digest of the request).  On one
machine the default SQLite file does (``neurotrack tune … --out DIR`` in several shells);
across machines give a database server reachable from all of them, e.g.
``neurotrack tune … --storage postgresql://user:password@host/db`` on each (with its
driver installed; SQLite over a network file system is not safe).  Each process writes
its own output directory at the end, from all the trials in the storage.

Optuna is an optional extra (``pip install "neurotrack[tune]"``), imported inside the
functions that need it; :func:`parse_param`, :func:`parse_constraint` and
:func:`plan_tune` work without it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from neurotrack.batch import loop_features, simulate_batch
from neurotrack.errors import InputError, RunError
from neurotrack.experiments.benchmark import Interval, t_interval
from neurotrack.experiments.tables import csv_text, float_text
from neurotrack.layout import METRIC_INDEX, METRIC_NAMES
from neurotrack.scenario import (
    SEED_LIMIT,
    Scenario,
    ScenarioError,
    split_assignment,
    with_overrides,
)
from neurotrack.scenario.schema import parse_range

STATISTICS = ("mean", "cvar90")
"""The statistics of a metric over the seeds a trial can minimise."""

SAMPLERS = ("tpe", "cmaes", "gp", "nsga2")
"""The Optuna samplers: TPE (default, one objective), CMA-ES, Gaussian process, NSGA-II
(default with two or more objectives)."""

SAMPLER_PACKAGES = {"cmaes": ("cmaes", "cmaes"), "gp": ("torch", "torch")}
"""Samplers that need a package Optuna does not install: module, pip name."""

HELDOUT_OFFSET = 1_000_000
"""The first held-out seed is ``sim.seed + HELDOUT_OFFSET``: never a tuning seed for
``runs_per_trial`` ≤ this."""

CVAR_LEVEL = 0.9
"""cvar90 averages the worst 1 − CVAR_LEVEL of the seeds (the largest values)."""

INSTALL = 'pip install "neurotrack[tune]"'

_CONSTRAINT = re.compile(r"^\s*([A-Za-z0-9_]+)\s*(<=|>=)\s*(\S+)\s*$")


class TuneError(InputError):
    """A tuning request that cannot be carried out as asked (exit 2)."""


class InfeasibleError(RunError):
    """The study ran but no trial met the constraints, or every trial failed (exit 1)."""


def _optuna():
    try:
        import optuna  # optional extra: only tuning needs it
    except ImportError:
        raise TuneError(f"tuning needs Optuna; install it with {INSTALL}") from None
    return optuna


def require_optuna() -> None:
    """Raise :class:`TuneError` with the install command when Optuna is missing."""
    _optuna()


@dataclass(frozen=True)
class ParamRange:
    """The range a trial draws one scenario setting from.

    Attributes
    ----------
    key : str
        Dotted scenario key, e.g. ``controller.c1``.
    low, high : float
        Bounds, both included; ``low < high``.
    log : bool
        Draw uniformly in log(value) (needs ``low > 0``).
    integer : bool
        Draw whole numbers (the bounds are whole numbers).
    tied : tuple of str
        Other keys that take the same value as ``key`` in every trial (``b1,d1=…``: one
        draw sets both); ``key`` names the value in the study.
    """

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    tied: tuple[str, ...] = ()

    @property
    def keys(self) -> tuple[str, ...]:
        """Every key this range sets: ``key``, then ``tied``."""
        return (self.key, *self.tied)

    def text(self) -> str:
        """The range as ``parse_param`` reads it."""
        lo, hi = (
            (str(int(self.low)), str(int(self.high)))
            if self.integer
            else (float_text(self.low), float_text(self.high))
        )
        flags = (":int" if self.integer else "") + (":log" if self.log else "")
        return f"{','.join(self.keys)}={lo}:{hi}{flags}"

    def suggest(self, trial) -> float | int:
        """The value an Optuna trial draws for this setting."""
        if self.integer:
            return int(trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log))
        return float(trial.suggest_float(self.key, self.low, self.high, log=self.log))


def parse_param(text: str) -> ParamRange:
    """Read ``KEY=LO:HI`` with optional ``:log`` and ``:int`` flags.

    ``controller.c1=0.1:20:log`` draws C1 in [0.1, 20] uniformly in log scale;
    ``controller.mpc.horizon=10:60:int`` draws whole numbers; ``controller.lqr.q[1]=…``
    one entry of a list; ``controller.b1,controller.d1=0.5:8:log`` one value for both
    keys.  The keys are checked against the scenario by :func:`plan_tune`.

    Raises
    ------
    TuneError
        No ``=``, a key that is not dotted or is given twice, bounds that are not
        numbers, ``LO ≥ HI``, ``:log`` with ``LO ≤ 0``, ``:int`` with fractional bounds,
        an unknown flag.
    """
    names, sep, rest = text.partition("=")
    splits = [split_assignment(f"{name}={rest}") for name in names.split(",")]
    if not sep or any(split is None for split in splits):
        raise TuneError(
            f"malformed --param {text!r}: expected KEY=LO:HI[:log][:int] with a dotted "
            "key (or KEY,KEY,…= for one value of several keys), e.g. "
            "controller.c1=0.1:20:log"
        )
    keys = [split[0] for split in splits if split is not None]
    if len(set(keys)) < len(keys):
        raise TuneError(f"--param {text!r}: a key is named twice")
    try:
        low, high, log, integer = parse_range(rest)
    except ValueError as exc:
        raise TuneError(f"--param {text!r}: {exc}") from None
    return ParamRange(keys[0], low, high, log, integer, tuple(keys[1:]))


@dataclass(frozen=True)
class Constraint:
    """A bound on a metric's statistic over the tuning seeds.

    Attributes
    ----------
    metric : str
        A name of :data:`neurotrack.layout.METRIC_NAMES`.
    op : str
        ``"<="`` or ``">="``.
    bound : float
        In the metric's unit.
    """

    metric: str
    op: str
    bound: float

    def text(self) -> str:
        """The constraint as ``parse_constraint`` reads it."""
        return f"{self.metric}{self.op}{float_text(self.bound)}"

    def violation(self, value: float) -> float:
        """How far ``value`` is past the bound: ≤ 0 feasible, > 0 infeasible."""
        return value - self.bound if self.op == "<=" else self.bound - value


def _check_metric(name: str, what: str) -> None:
    if name not in METRIC_INDEX:
        raise TuneError(f"unknown {what} metric {name!r}; choose from: {', '.join(METRIC_NAMES)}")


def parse_constraint(text: str) -> Constraint:
    """Read ``METRIC<=BOUND`` or ``METRIC>=BOUND``, e.g. ``peak_torque<=15``.

    Raises
    ------
    TuneError
        Not of that form, an unknown metric, a bound that is not a finite number.
    """
    match = _CONSTRAINT.match(text)
    if match is None:
        raise TuneError(
            f"malformed --constraint {text!r}: expected METRIC<=BOUND or METRIC>=BOUND, "
            "e.g. peak_torque<=15"
        )
    metric, op, bound_text = match.groups()
    _check_metric(metric, "constraint")
    try:
        bound = float(bound_text)
    except ValueError:
        bound = math.nan
    if not math.isfinite(bound):
        raise TuneError(f"--constraint {text!r}: the bound {bound_text!r} is not a finite number")
    return Constraint(metric, op, bound)


def statistic(values: np.ndarray, name: str) -> float:
    """The statistic ``name`` of the finite entries of ``values``.

    ``mean``: their mean.  ``cvar90``: the mean of the largest ⌈0.1 n⌉ of them (at least
    one), the conditional value at risk at 90 % of a cost.  NaN when none is finite.
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan
    if name == "mean":
        return float(np.mean(x))
    if name == "cvar90":
        worst = max(1, math.ceil((1.0 - CVAR_LEVEL) * x.size - 1e-9))
        return float(np.mean(np.sort(x)[-worst:]))
    raise TuneError(f"unknown statistic {name!r}; choose from: {', '.join(STATISTICS)}")


@dataclass(frozen=True, eq=False)
class TuneSpec:
    """A checked tuning request (see :func:`plan_tune`).

    Attributes
    ----------
    scenario : Scenario
        The scenario tuned, before any trial's values.
    params : tuple of ParamRange
    objectives : tuple of str
        Metrics minimised.
    constraints : tuple of Constraint
    statistic : str
        ``"mean"`` or ``"cvar90"``, of the objectives and the constraints alike.
    trials : int
        Finished trials (complete or failed) the study should hold.
    runs_per_trial : int
        K, the number of tuning seeds.
    sampler : str
        One of :data:`SAMPLERS`.
    sampler_seed : int
    tuning_seeds : ndarray of int64, shape (K,)
        ``sim.seed + 0 … K − 1``.
    heldout_seeds : ndarray of int64, shape (N,)
        ``sim.seed + HELDOUT_OFFSET + 0 … N − 1``.
    study_name : str
        ``<scenario name>-<digest>``: the digest covers everything but ``trials``, so a
        larger budget continues the same study and any other change starts a new one.
    cells : tuple of Scenario
        The scenarios each trial runs on the tuning seeds: ``(scenario,)``, or the cells
        of a benchmark (:mod:`neurotrack.experiments.tuned`), whose runs pool, cell after
        cell, into one statistic.
    """

    scenario: Scenario
    params: tuple[ParamRange, ...]
    objectives: tuple[str, ...]
    constraints: tuple[Constraint, ...]
    statistic: str
    trials: int
    runs_per_trial: int
    sampler: str
    sampler_seed: int
    tuning_seeds: np.ndarray
    heldout_seeds: np.ndarray
    study_name: str
    cells: tuple[Scenario, ...] = ()

    def manifest(self) -> dict[str, Any]:
        """The request as JSON-ready data (the scenario by name)."""
        return {
            "scenario": self.scenario.name,
            "study_name": self.study_name,
            "params": [p.text() for p in self.params],
            "objectives": list(self.objectives),
            "constraints": [c.text() for c in self.constraints],
            "statistic": self.statistic,
            "trials": self.trials,
            "runs_per_trial": self.runs_per_trial,
            "sampler": self.sampler,
            "sampler_seed": self.sampler_seed,
            "tuning_seeds": [int(self.tuning_seeds[0]), int(self.tuning_seeds[-1])],
            "heldout_seeds": [int(self.heldout_seeds[0]), int(self.heldout_seeds[-1])],
            "cells": len(self.cells),
        }

    @property
    def metrics(self) -> tuple[str, ...]:
        """The objectives, then the constraints' other metrics, each once."""
        return tuple(dict.fromkeys([*self.objectives, *(c.metric for c in self.constraints)]))


def _check_key(scenario: Scenario, p: ParamRange) -> None:
    if p.key == "sim.seed":
        raise TuneError(
            "--param sim.seed: the seeds are the tuning and held-out seeds; not tunable"
        )
    for value in (p.low, p.high):
        v: float | int = int(value) if p.integer else float(value)
        try:
            with_overrides(scenario, dict.fromkeys(p.keys, v), f"--param {p.text()}")
        except ScenarioError as exc:
            raise TuneError(str(exc)) from None


def plan_tune(
    scenario: Scenario,
    params: Sequence[ParamRange | str],
    objectives: Sequence[str],
    constraints: Sequence[Constraint | str] = (),
    statistic: str = "mean",
    trials: int = 50,
    runs_per_trial: int = 16,
    sampler: str | None = None,
    sampler_seed: int = 0,
    heldout: int = 64,
    cells: Sequence[Scenario] | None = None,
    seed_base: int | None = None,
    name: str | None = None,
) -> TuneSpec:
    """Check a tuning request and fix its seeds and study name.

    Parameters
    ----------
    scenario : Scenario
    params : sequence of ParamRange or str
        At least one; strings are read by :func:`parse_param`; one range per key.
    objectives : sequence of str
        At least one metric name, each once.
    constraints : sequence of Constraint or str
        Strings are read by :func:`parse_constraint`.
    statistic : str
        One of :data:`STATISTICS`.
    trials, runs_per_trial : int
        ≥ 1.
    sampler : str, optional
        One of :data:`SAMPLERS`; default ``tpe`` for one objective, ``nsga2`` for more.
    sampler_seed : int
        ≥ 0.
    heldout : int
        Held-out seeds, ≥ 2 (an interval needs two).
    cells : sequence of Scenario, optional
        Run every trial on each of these (default: ``scenario`` alone); each must take
        every range.
    seed_base : int, optional
        First tuning seed (default ``scenario.sim.seed``); ≥ 0.
    name : str, optional
        The study name's stem (default the scenario's name).

    Raises
    ------
    TuneError
        Any of the above violated; a key the scenario does not have or a bound it
        refuses (the message of :func:`neurotrack.scenario.with_overrides`); CMA-ES with
        several objectives or with constraints (it supports neither); a sampler whose
        package is missing (:data:`SAMPLER_PACKAGES`).
    """
    ranges = tuple(parse_param(p) if isinstance(p, str) else p for p in params)
    if not ranges:
        raise TuneError("nothing to tune: give --param KEY=LO:HI (or params in [tune])")
    keys = [k for p in ranges for k in p.keys]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise TuneError(f"--param given twice for: {', '.join(twice)}")
    runs_on = (scenario,) if cells is None else tuple(cells)
    if not runs_on:
        raise TuneError("no scenario to run the trials on")
    for p in ranges:
        for cell in runs_on:
            _check_key(cell, p)
    objectives = tuple(objectives)
    if not objectives:
        raise TuneError("no objective: give --objective METRIC, e.g. position_rmse")
    for metric in objectives:
        _check_metric(metric, "objective")
    if len(set(objectives)) < len(objectives):
        raise TuneError(f"an objective is given twice: {', '.join(objectives)}")
    bounds = tuple(parse_constraint(c) if isinstance(c, str) else c for c in constraints)
    if statistic not in STATISTICS:
        raise TuneError(f"unknown statistic {statistic!r}; choose from: {', '.join(STATISTICS)}")
    for what, value, least in (
        ("trials", trials, 1),
        ("runs per trial", runs_per_trial, 1),
        ("held-out seeds", heldout, 2),
        ("sampler seed", sampler_seed, 0),
    ):
        if int(value) != value or value < least:
            raise TuneError(f"{what} must be a whole number ≥ {least} (got {value})")
    if runs_per_trial > HELDOUT_OFFSET:
        raise TuneError(f"runs per trial must be ≤ {HELDOUT_OFFSET} (got {runs_per_trial})")
    chosen = sampler or ("nsga2" if len(objectives) > 1 else "tpe")
    if chosen not in SAMPLERS:
        raise TuneError(f"unknown sampler {chosen!r}; choose from: {', '.join(SAMPLERS)}")
    if chosen == "cmaes" and (len(objectives) > 1 or bounds):
        raise TuneError(
            "the CMA-ES sampler takes one objective and no constraints; use tpe or gp "
            "(one objective) or nsga2 (several)"
        )
    needs = SAMPLER_PACKAGES.get(chosen)
    if needs is not None and importlib.util.find_spec(needs[0]) is None:
        raise TuneError(
            f"the {chosen} sampler needs the package {needs[0]!r}; install it with "
            f"pip install {needs[1]}, or choose another --sampler"
        )
    base = int(scenario.sim.seed) if seed_base is None else int(seed_base)
    if base < 0:
        raise TuneError(f"the first tuning seed must be ≥ 0 (got {base})")
    if base + HELDOUT_OFFSET + int(heldout) > SEED_LIMIT:
        raise TuneError(
            f"the held-out seeds sim.seed + {HELDOUT_OFFSET} + 0 … {int(heldout) - 1} must "
            f"stay below 2**62 = {SEED_LIMIT}: lower sim.seed (got {base})"
        )
    tuning_seeds = base + np.arange(int(runs_per_trial), dtype=np.int64)
    heldout_seeds = base + HELDOUT_OFFSET + np.arange(int(heldout), dtype=np.int64)
    identity = {
        "scenario": scenario.model_dump(mode="json"),
        "params": [p.text() for p in ranges],
        "objectives": list(objectives),
        "constraints": [c.text() for c in bounds],
        "statistic": statistic,
        "runs_per_trial": int(runs_per_trial),
        "sampler": chosen,
        "sampler_seed": int(sampler_seed),
    }
    # Only what a plain tune does not set joins the identity: its study names stay.
    if seed_base is not None:
        identity["seed_base"] = base
    if cells is not None:
        identity["cells"] = [c.model_dump(mode="json") for c in runs_on]
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:12]
    return TuneSpec(
        scenario=scenario,
        params=ranges,
        objectives=objectives,
        constraints=bounds,
        statistic=statistic,
        trials=int(trials),
        runs_per_trial=int(runs_per_trial),
        sampler=chosen,
        sampler_seed=int(sampler_seed),
        tuning_seeds=tuning_seeds,
        heldout_seeds=heldout_seeds,
        study_name=f"{scenario.name if name is None else name}-{digest}",
        cells=runs_on,
    )


def assignments(spec: TuneSpec, values: Mapping[str, object]) -> dict[str, object]:
    """A trial's values (by range key, as the study holds them) as scenario overrides:
    each value set at its key and at the keys tied to it."""
    out = dict(values)
    for p in spec.params:
        if p.key in values:
            out.update(dict.fromkeys(p.tied, values[p.key]))
    return out


def tuned_scenario(
    spec: TuneSpec, values: Mapping[str, object], seed: int | None = None, base=None
):
    """The scenario (or ``base``) with a trial's values (and, given, ``sim.seed = seed``)."""
    overrides = assignments(spec, values)
    if seed is not None:
        overrides["sim.seed"] = int(seed)
    return with_overrides(spec.scenario if base is None else base, overrides, "tuned values")


def trial_seed(sampler_seed: int, number: int) -> int:
    """The seed of the sampler that draws trial ``number`` (the trials in the study)."""
    return int.from_bytes(
        hashlib.sha256(f"{sampler_seed}:{number}".encode()).digest()[:4], "little"
    )


def _constraints_of(trial) -> tuple[float, ...]:
    return tuple(trial.user_attrs.get("constraints", ()))


def make_sampler(spec: TuneSpec, seed: int):
    """The Optuna sampler of ``spec.sampler`` with ``seed`` (and the constraints)."""
    optuna = _optuna()
    # Optuna 5 reads the constraints each trial sets (_objective); Optuna 4 asks this.
    legacy = spec.constraints and not hasattr(optuna.trial.Trial, "set_constraint")
    given = {"constraints_func": _constraints_of} if legacy else {}
    if spec.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, **given)
    if spec.sampler == "gp":
        return optuna.samplers.GPSampler(seed=seed, **given)
    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, **given)
    return optuna.samplers.CmaEsSampler(seed=seed)


class _TrialFailed(RunError):
    """A trial whose runs diverged, whose statistic is not finite, or whose values are
    not a valid scenario together: state FAIL."""


def constraint_statistic(values: np.ndarray, spec: TuneSpec, c: Constraint) -> float:
    """The statistic a constraint bounds: ``spec.statistic`` of its metric, over the
    tail that can break it with cvar90 (the largest values for ``<=``, the smallest for
    ``>=``)."""
    if spec.statistic == "cvar90" and c.op == ">=":
        return -statistic(-np.asarray(values, dtype=float), "cvar90")
    return statistic(values, spec.statistic)


def evaluate(
    spec: TuneSpec, values: Mapping[str, object], seeds: np.ndarray
) -> tuple[np.ndarray, int]:
    """Each run's metrics for a parameter set, and how many runs diverged.

    Returns
    -------
    metrics : ndarray, shape (len(spec.cells) * len(seeds), len(spec.metrics))
        Cell after cell, seeds in order within a cell; NaN rows for diverged runs.
    diverged : int
    """
    columns = [METRIC_INDEX[m] for m in spec.metrics]
    parts, diverged = [], 0
    scenarios = [tuned_scenario(spec, values, base=cell) for cell in spec.cells]
    # One compiled loop for all the cells, whatever features each turns on.
    features = loop_features(scenarios)
    for scenario in scenarios:
        batch = simulate_batch(scenario, seeds=seeds, features=features)
        out = batch.metrics[:, columns].copy()
        out[batch.diverged] = np.nan
        parts.append(out)
        diverged += int(batch.diverged.sum())
    return np.concatenate(parts), diverged


def _objective(spec: TuneSpec) -> Callable[[Any], tuple[float, ...]]:
    def objective(trial) -> tuple[float, ...]:
        values = {p.key: p.suggest(trial) for p in spec.params}
        try:
            per_seed, diverged = evaluate(spec, values, spec.tuning_seeds)
        except ScenarioError as exc:
            # Values each within its range may still break a check across keys
            # (v_min < v_max): that set is not a scenario, so the trial fails.
            trial.set_user_attr("statistics", {})
            trial.set_user_attr("invalid", str(exc).splitlines()[-1].strip())
            raise _TrialFailed(str(exc)) from None
        stats = {m: statistic(per_seed[:, j], spec.statistic) for j, m in enumerate(spec.metrics)}
        trial.set_user_attr("diverged", diverged)
        trial.set_user_attr("statistics", {m: float_text(v) for m, v in stats.items()})
        if diverged:
            runs = spec.runs_per_trial * len(spec.cells)
            raise _TrialFailed(f"{diverged} of {runs} runs diverged")
        bad = [m for m, v in stats.items() if not math.isfinite(v)]
        if bad:
            raise _TrialFailed(f"no finite value of {', '.join(bad)}")
        violations = [
            c.violation(constraint_statistic(per_seed[:, spec.metrics.index(c.metric)], spec, c))
            for c in spec.constraints
        ]
        trial.set_user_attr("constraints", violations)
        if hasattr(trial, "set_constraint"):
            for c, v in zip(spec.constraints, violations, strict=True):
                trial.set_constraint(c.text(), v)
        return tuple(stats[m] for m in spec.objectives)

    return objective


def finished(trials) -> int:
    """How many of a study's trials count towards its budget: complete ones, and failed
    ones that ran to the end (diverged runs, invalid values).  A trial cut short by an
    interrupt (FAIL without statistics, or RUNNING for ever after a crash) does not
    count, so a resumed study runs it again.

    Parameters
    ----------
    trials : sequence of optuna.trial.FrozenTrial
        ``study.get_trials()``.
    """
    return _counted(_optuna(), trials)


def _counted(optuna, trials) -> int:
    state = optuna.trial.TrialState
    return sum(
        t.state == state.COMPLETE or (t.state == state.FAIL and "statistics" in t.user_attrs)
        for t in trials
    )


def run_study(
    spec: TuneSpec,
    storage: str | None,
    on_trial: Callable[[Any, Any], None] | None = None,
    log: bool = False,
):
    """Run the study until it holds ``spec.trials`` finished trials.

    One trial at a time: before each, the process counts the finished trials in the
    storage, so an interrupted study resumed with the same request, or several
    processes on one storage, reach the total together (each process may add at most
    the one trial it was running when the total was reached).

    Parameters
    ----------
    spec : TuneSpec
    storage : str or None
        An Optuna storage URL: ``sqlite:///path/study.db``, a server database
        (``postgresql://…``, ``mysql://…``) for several machines; None keeps the study
        in memory (no resume).
    on_trial : callable, optional
        Called as ``on_trial(study, trial)`` after each trial this process ran.
    log : bool
        Keep Optuna's own log lines (one per trial); off by default.

    Returns
    -------
    optuna.Study
    """
    optuna = _optuna()
    verbosity = optuna.logging.get_verbosity()
    if not log:
        # A failed trial is a result here, not news: Optuna would log it with a traceback.
        optuna.logging.set_verbosity(optuna.logging.ERROR)
    try:
        return _run_study(optuna, spec, storage, on_trial)
    finally:
        optuna.logging.set_verbosity(verbosity)


OPEN_ATTEMPTS = 8
"""Tries to open the study: processes that start together on a new database race to
create its tables, and the losers see an integrity error once."""


def _open_study(optuna, spec: TuneSpec, storage: str | None):
    for attempt in range(OPEN_ATTEMPTS):
        try:
            return optuna.create_study(
                storage=storage,
                study_name=spec.study_name,
                directions=["minimize"] * len(spec.objectives),
                load_if_exists=True,
                sampler=make_sampler(spec, trial_seed(spec.sampler_seed, 0)),
            )
        except Exception as exc:
            # Only the storage's own errors (SQLAlchemy, sqlite3, Optuna's) are retried.
            if attempt == OPEN_ATTEMPTS - 1 or type(exc).__module__.split(".")[0] not in (
                "sqlalchemy",
                "sqlite3",
                "optuna",
            ):
                raise
            time.sleep(0.05 * 2**attempt)
    raise AssertionError("unreachable")


def _run_study(optuna, spec: TuneSpec, storage: str | None, on_trial):
    study = _open_study(optuna, spec, storage)
    study.set_user_attr("spec", spec.manifest())
    objective = _objective(spec)
    callbacks = [] if on_trial is None else [on_trial]
    while True:
        trials = study.get_trials(deepcopy=False)
        if _counted(optuna, trials) >= spec.trials:
            return study
        study.sampler = make_sampler(spec, trial_seed(spec.sampler_seed, len(trials)))
        study.optimize(objective, n_trials=1, catch=(_TrialFailed,), callbacks=callbacks)


@dataclass(frozen=True)
class Figures:
    """A metric's figures over seeds: the study's statistic and the 95 % t interval of
    the mean, over the runs that did not diverge.

    Attributes
    ----------
    statistic : float
        ``spec.statistic`` of the values.
    interval : Interval
        n, mean, low, high.
    diverged : int
        Runs that diverged.
    """

    statistic: float
    interval: Interval
    diverged: int

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready (non-finite values stay floats; the writer turns them to null)."""
        i = self.interval
        return {
            "statistic": self.statistic,
            "n": i.n,
            "mean": i.mean,
            "low": i.low,
            "high": i.high,
            "diverged": self.diverged,
        }


@dataclass(frozen=True)
class TunedPoint:
    """The best trial, or one point of the Pareto front, with its figures.

    Attributes
    ----------
    number : int
        The trial's number in the study.
    params : dict
        Dotted key -> tuned value.
    tuning, heldout : dict of str -> Figures
        Per metric of ``spec.metrics``, on the tuning and on the held-out seeds.
    heldout_first : dict of str -> float
        Each metric on the first held-out seed alone: what ``neurotrack run best.toml``
        reports.
    """

    number: int
    params: dict[str, float | int]
    tuning: dict[str, Figures]
    heldout: dict[str, Figures]
    heldout_first: dict[str, float]


def _figures(spec: TuneSpec, per_seed: np.ndarray, diverged: int) -> dict[str, Figures]:
    return {
        m: Figures(statistic(per_seed[:, j], spec.statistic), t_interval(per_seed[:, j]), diverged)
        for j, m in enumerate(spec.metrics)
    }


def _pareto(points: list[tuple[int, tuple[float, ...]]]) -> list[int]:
    """The numbers of the non-dominated points, in order of the first objective."""
    front = [
        (values, n)
        for n, values in points
        if not any(
            all(o <= v for o, v in zip(other, values, strict=True)) and other != values
            for _, other in points
        )
    ]
    return [n for _, n in sorted(front)]


@dataclass(frozen=True, eq=False)
class TuneResult:
    """A study and its validation on the held-out seeds.

    Attributes
    ----------
    spec : TuneSpec
    study : optuna.Study
    best : list of TunedPoint
        The best feasible trial (one objective) or the Pareto front of the feasible
        trials (two or more, ordered by the first objective); empty when none.
    best_scenario : Scenario or None
        The scenario with the first point's values and ``sim.seed`` the first held-out
        seed (``best.toml``); None when ``best`` is empty.
    message : str
        Empty, or why there is no best point (no feasible or no complete trial).
    """

    spec: TuneSpec
    study: Any
    best: list[TunedPoint] = field(default_factory=list)
    best_scenario: Scenario | None = None
    message: str = ""

    def _rows(self):
        optuna = _optuna()
        complete = optuna.trial.TrialState.COMPLETE
        for t in sorted(self.study.get_trials(deepcopy=False), key=lambda t: t.number):
            stats = t.user_attrs.get("statistics", {})
            cons = t.user_attrs.get("constraints")
            feasible = t.state == complete and cons is not None and all(c <= 0 for c in cons)
            yield t, stats, feasible

    def trials_csv(self) -> str:
        """One row per trial: number, state, each parameter, each metric's statistic,
        feasible, diverged runs.  Numbers as ``repr``; empty where a value is missing."""
        keys = [p.key for p in self.spec.params]
        header = ["number", "state", *keys, *self.spec.metrics, "feasible", "diverged"]
        rows = []
        for t, stats, feasible in self._rows():
            values = [float_text(float(t.params[k])) if k in t.params else "" for k in keys]
            rows.append(
                [
                    str(t.number),
                    t.state.name,
                    *values,
                    *(stats.get(m, "") for m in self.spec.metrics),
                    "true" if feasible else "false",
                    str(t.user_attrs.get("diverged", "")),
                ]
            )
        return csv_text(header, rows)

    def summary(self) -> dict[str, Any]:
        """The request, the trial counts by state, and each best point's figures."""
        states: dict[str, int] = {}
        n_feasible = 0
        for t, _, feasible in self._rows():
            states[t.state.name] = states.get(t.state.name, 0) + 1
            n_feasible += feasible
        return {
            **self.spec.manifest(),
            "trials_by_state": dict(sorted(states.items())),
            "feasible_trials": n_feasible,
            "message": self.message,
            "best": [
                {
                    "number": p.number,
                    "params": p.params,
                    "tuning": {m: f.as_dict() for m, f in p.tuning.items()},
                    "heldout": {m: f.as_dict() for m, f in p.heldout.items()},
                    "heldout_first_seed": int(self.spec.heldout_seeds[0]),
                    "heldout_first": p.heldout_first,
                }
                for p in self.best
            ],
        }


def validate(spec: TuneSpec, study) -> TuneResult:
    """Re-run the best feasible trial, or each Pareto point, on tuning and held-out seeds.

    Returns
    -------
    TuneResult
        With ``best`` empty and ``message`` saying why when no trial is complete and
        feasible (the caller reports it: :class:`InfeasibleError` in the CLI).
    """
    optuna = _optuna()
    complete = [
        t
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        if t.values is not None
    ]
    if not complete:
        return TuneResult(
            spec, study, message="every trial failed (its runs diverged or a metric was undefined)"
        )
    feasible = [t for t in complete if all(c <= 0 for c in _constraints_of(t))]
    if not feasible:
        least = min(complete, key=lambda t: (max(_constraints_of(t)), t.number))
        worst = [
            f"{c.text()} (trial {least.number}: {c.metric} {spec.statistic} = "
            f"{float(least.user_attrs['statistics'][c.metric]):.6g})"
            for c, v in zip(spec.constraints, _constraints_of(least), strict=True)
            if v > 0
        ]
        return TuneResult(
            spec,
            study,
            message=f"no trial met the constraints: {len(complete)} complete trials, "
            f"the nearest missed {', '.join(worst)}",
        )
    by_number = {t.number: t for t in feasible}
    if len(spec.objectives) == 1:
        numbers = [min(feasible, key=lambda t: (t.values[0], t.number)).number]
    else:
        numbers = _pareto([(t.number, tuple(t.values)) for t in feasible])
    best = []
    for n in numbers:
        params = dict(by_number[n].params)
        tuning = evaluate(spec, params, spec.tuning_seeds)
        heldout = evaluate(spec, params, spec.heldout_seeds)
        first = heldout[0][0]
        best.append(
            TunedPoint(
                n,
                params,
                _figures(spec, *tuning),
                _figures(spec, *heldout),
                {m: float(first[j]) for j, m in enumerate(spec.metrics)},
            )
        )
    scenario = tuned_scenario(spec, best[0].params, int(spec.heldout_seeds[0]))
    return TuneResult(spec, study, best, scenario)
