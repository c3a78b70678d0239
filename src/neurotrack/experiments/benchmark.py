"""The controller benchmark: a suite of cells, every controller over the same seeds, paired
statistics against a baseline controller, the leaderboard tables.

A *suite* (``neurotrack/presets/suites/NAME.toml`` or any file of that form) names
trajectories (scenario presets or files) and variants (override fragments,
``neurotrack/presets/overlays/NAME.toml``; ``nominal`` is the preset as shipped); a *cell*
is one trajectory under one variant.  Each controller of the suite runs in every cell with
the seeds ``seed_base + 0 … seed_base + N - 1``, the same seeds for every controller and
every cell.  Every random number of a run comes from ``SeedSequence(seed, spawn_key=
(source, part))`` (:func:`neurotrack.sensors.noise_generators`), whatever the controller,
so in a given seed every controller sees the same process noise, sensor noise, faults and
initial-estimate error: *common random numbers*.  The difference of two controllers'
metrics in one seed is then free of the noise they share, and the paired t interval of
those differences is much narrower than the unpaired comparison of two means.

:func:`load_suite` reads a suite, :func:`plan_benchmark` validates every cell × controller
scenario, :func:`run_benchmark` runs them (:mod:`neurotrack.experiments.executor`: this
process, a local pool or a Dask cluster) and gives a :class:`BenchmarkResult`, whose
methods give the text of ``benchmark.csv``, ``leaderboard.csv`` and ``leaderboard.md``.
:func:`neurotrack.io.benchmark.write_benchmark` writes the directory with the figures.

Statistics (per cell, controller and key metric; a diverged run has NaN metrics and is
counted): over the seeds with a finite value, n, the mean and the one-sample t interval
x̄ ± t₀.₉₇₅,ₙ₋₁·s/√n; over the seeds where both the controller's and the baseline's values
are finite, the paired difference d_j = m_c,j − m_b,j with d̄ ± t₀.₉₇₅,ₙ₋₁·s_d/√n (equal to
``scipy.stats.ttest_rel(m_c, m_b).confidence_interval(0.95)``).  n < 2 gives NaN bounds;
s = 0 a degenerate interval.  Every interval is for one comparison: there is no
correction for the many comparisons of a leaderboard.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math
import os
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
from scipy.stats import t as student_t

from neurotrack.batch import loop_features
from neurotrack.experiments.errors import SweepError
from neurotrack.experiments.executor import DEFAULT_CHUNK, Runner, pack_tasks
from neurotrack.experiments.tables import csv_text, float_text, run_rows
from neurotrack.layout import METRIC_INDEX, METRIC_NAMES, METRIC_UNITS
from neurotrack.params import CONTROLLER
from neurotrack.scenario import (
    SEED_LIMIT,
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_to_toml,
    with_overrides,
)

KEY_METRICS = (
    "position_rmse",
    "cross_track_rmse",
    "along_track_rmse",
    "velocity_jump",
    "v_cmd_jerk_rms",
    "control_effort",
    "torque_saturation_fraction",
    "settling_time",
)
"""The metrics of the leaderboard, in column order; lower is better for each."""

PRIMARY_METRIC = "position_rmse"
"""The metric the controllers are ranked by."""

CONFIDENCE = 0.95
"""Coverage of every interval."""

NOMINAL = "nominal"
"""The variant without an overlay: the trajectory preset as shipped."""

DEFAULT_SUITE = "default"
DEFAULT_BASELINE = "bioinspired"
DEFAULT_SEEDS = 64
DEFAULT_CONTROLLERS = ("bioinspired", "conventional", "pure_pursuit", "lqr", "mpc")
"""A suite's controllers when it lists none."""

SUITE_KEYS = (
    "description",
    "trajectories",
    "variants",
    "controllers",
    "baseline",
    "seeds",
    "seed_base",
    "overrides",
    "tune_params",
)
"""The keys a suite file may hold."""

NEEDS = MappingProxyType({"mpc": ("osqp", "pip install 'neurotrack[mpc]'")})
"""Controller kind -> (the optional package it needs, the command that installs it)."""

MANIFEST_FORMAT = 1

LEADERBOARD_COLUMNS = (
    "cell",
    "controller",
    "metric",
    "n",
    "mean",
    "ci_low",
    "ci_high",
    "baseline",
    "diff_mean",
    "diff_low",
    "diff_high",
    "rank",
    "diff_n",
    "diverged",
)
"""Columns of ``leaderboard.csv`` (long form: one row per cell, controller and metric)."""


class BenchmarkError(SweepError):
    """A benchmark request that cannot be carried out as asked (exit 2)."""


def _empty() -> Mapping[str, Any]:
    return MappingProxyType({})


# ---------------------------------------------------------------------------------------
# Statistics


class Interval(NamedTuple):
    """A mean and its two-sided t interval.

    Attributes
    ----------
    n : int
        Number of values (of pairs, for a paired difference) used.
    mean : float
        NaN when n = 0.
    low, high : float
        Bounds of the :data:`CONFIDENCE` interval; NaN when n < 2.
    """

    n: int
    mean: float
    low: float
    high: float


def _interval(x: np.ndarray, confidence: float) -> Interval:
    n = int(x.size)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan)
    mean = float(np.mean(x))
    if n < 2:
        return Interval(n, mean, math.nan, math.nan)
    half = float(student_t.ppf(0.5 + confidence / 2, n - 1)) * float(np.std(x, ddof=1))
    half /= math.sqrt(n)
    return Interval(n, mean, mean - half, mean + half)


def t_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """The one-sample t interval of the mean of the finite entries of ``values``.

    x̄ ± t_{(1+c)/2, n−1} · s/√n, s the sample standard deviation (ddof = 1).

    Parameters
    ----------
    values : array_like, shape (N,)
        NaN and ±inf entries (undefined metrics, diverged runs) are left out.
    confidence : float
        Coverage c of the interval.

    Returns
    -------
    Interval
    """
    x = np.asarray(values, dtype=float)
    return _interval(x[np.isfinite(x)], confidence)


def paired_interval(a: np.ndarray, b: np.ndarray, confidence: float = CONFIDENCE) -> Interval:
    """The paired t interval of the mean difference a − b.

    Over the pairs where both values are finite: d_j = a_j − b_j,
    d̄ ± t_{(1+c)/2, n−1} · s_d/√n, which equals
    ``scipy.stats.ttest_rel(a, b).confidence_interval(c)`` on those pairs.

    Parameters
    ----------
    a, b : array_like, shape (N,)
        The same N seeds, in the same order (common random numbers).
    confidence : float

    Returns
    -------
    Interval
        n is the number of complete pairs.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be 1-D of one length (got {a.shape}, {b.shape})")
    both = np.isfinite(a) & np.isfinite(b)
    return _interval(a[both] - b[both], confidence)


def rank_order(labels: Sequence[str], means: Sequence[float]) -> dict[str, int]:
    """Ranks 1, 2, … by ascending mean; a NaN mean ranks after every finite one; ties (and
    NaNs among themselves) are broken by label, so the ranks are always a permutation."""
    order = sorted(
        zip(labels, means, strict=True),
        key=lambda lm: (math.isnan(lm[1]), 0.0 if math.isnan(lm[1]) else lm[1], lm[0]),
    )
    return {label: i + 1 for i, (label, _) in enumerate(order)}


@dataclass(frozen=True)
class LeaderboardRow:
    """One row of ``leaderboard.csv``: a controller's statistics of one metric in one cell.

    ``diff`` is the paired difference to the baseline (NaN bounds, n = 0, for the
    baseline itself); ``rank`` the controller's rank by this metric's mean in the cell.
    """

    cell: str
    controller: str
    metric: str
    stats: Interval
    baseline: str
    diff: Interval
    rank: int
    diverged: int

    def cells(self) -> list[str]:
        """The row as CSV cell texts, in :data:`LEADERBOARD_COLUMNS` order."""
        return [
            self.cell,
            self.controller,
            self.metric,
            str(self.stats.n),
            float_text(self.stats.mean),
            float_text(self.stats.low),
            float_text(self.stats.high),
            self.baseline,
            float_text(self.diff.mean),
            float_text(self.diff.low),
            float_text(self.diff.high),
            str(self.rank),
            str(self.diff.n),
            str(self.diverged),
        ]


def leaderboard_rows(
    cells: Sequence[str],
    controllers: Sequence[str],
    baseline: str,
    metrics: Sequence[str],
    values: np.ndarray,
    diverged: np.ndarray,
    confidence: float = CONFIDENCE,
) -> list[LeaderboardRow]:
    """The statistics of a benchmark's runs, cell by cell, metric by metric.

    Parameters
    ----------
    cells, controllers : sequence of str
        Labels of the first two axes of ``values``.
    baseline : str
        One of ``controllers``.
    metrics : sequence of str
        Labels of the last axis of ``values``.
    values : ndarray, shape (n_cells, n_controllers, n_seeds, n_metrics)
        The metrics of every run; seed j is the same seed for every controller.
    diverged : ndarray of bool, shape (n_cells, n_controllers, n_seeds)
    confidence : float

    Returns
    -------
    list of LeaderboardRow
        Ordered by cell, metric, then controller as given.
    """
    b = list(controllers).index(baseline)
    rows = []
    for i, cell in enumerate(cells):
        for m, metric in enumerate(metrics):
            stats = [t_interval(values[i, k, :, m], confidence) for k in range(len(controllers))]
            ranks = rank_order(controllers, [s.mean for s in stats])
            for k, controller in enumerate(controllers):
                diff = (
                    Interval(0, math.nan, math.nan, math.nan)
                    if k == b
                    else paired_interval(values[i, k, :, m], values[i, b, :, m], confidence)
                )
                rows.append(
                    LeaderboardRow(
                        cell,
                        controller,
                        metric,
                        stats[k],
                        baseline,
                        diff,
                        ranks[controller],
                        int(np.sum(diverged[i, k])),
                    )
                )
    return rows


# ---------------------------------------------------------------------------------------
# Suites


@dataclass(frozen=True)
class Suite:
    """A benchmark suite as read from its file.

    Attributes
    ----------
    name : str
        The file's stem.
    source : str
        Where it was read from (for messages).
    description : str
    trajectories : Mapping[str, str]
        Label -> a preset name or a scenario file's path, in suite order.
    variants : Mapping[str, Mapping[str, object]]
        Label -> its dotted-key overrides (empty for ``nominal``), in suite order.
    controllers : Mapping[str, Mapping[str, object]]
        Label -> its ``controller.*`` dotted-key settings (``controller.kind`` included).
    baseline : str
    seeds, seed_base : int
        Default number of seeds per cell and first seed.
    overrides : Mapping[str, object]
        Dotted-key overrides applied to every cell after its variant.
    tune_params : Mapping[str, tuple of str]
        Controller label -> the ranges ``--tune-budget`` tunes it on, replacing its
        kind's natural parameters (:data:`neurotrack.experiments.tuned.NATURAL_PARAMS`).
    """

    name: str
    source: str
    description: str
    trajectories: Mapping[str, str]
    variants: Mapping[str, Mapping[str, object]]
    controllers: Mapping[str, Mapping[str, object]]
    baseline: str
    seeds: int
    seed_base: int
    overrides: Mapping[str, object]
    tune_params: Mapping[str, tuple[str, ...]] = field(default_factory=_empty)


def _presets_dir(kind: str):
    return resources.files("neurotrack").joinpath("presets", kind)


def _names_in(kind: str) -> list[str]:
    return sorted(
        entry.name.removesuffix(".toml")
        for entry in _presets_dir(kind).iterdir()
        if entry.name.endswith(".toml")
    )


def suite_names() -> list[str]:
    """Names of the shipped suites (stems of ``neurotrack/presets/suites/*.toml``), sorted."""
    return _names_in("suites")


def overlay_names() -> list[str]:
    """Names of the shipped variants: ``nominal`` and the stems of
    ``neurotrack/presets/overlays/*.toml``, sorted after it."""
    return [NOMINAL, *_names_in("overlays")]


def _is_path(text: str) -> bool:
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return text.endswith(".toml") or any(s in text for s in seps)


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BenchmarkError(f"{source}: not valid TOML: {exc}") from None


def _read_path(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BenchmarkError(f"{path}: {what} file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BenchmarkError(f"{path}: cannot read the {what} file ({exc})") from None


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, object]:
    """Nested tables as dotted keys: ``{"sensors": {"v_std": 0.1}}`` -> ``{"sensors.v_std":
    0.1}``; keys that are dotted already stay as they are."""
    out: dict[str, object] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _string_list(data: Mapping[str, Any], key: str, source: str) -> list[str]:
    value = data.get(key)
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(v, str) and v.strip() for v in value)
    ):
        raise BenchmarkError(f"{source}: {key} must be a non-empty list of names")
    if len(set(value)) != len(value):
        raise BenchmarkError(f"{source}: {key} names one entry twice")
    return [v.strip() for v in value]


def _label(name: str) -> str:
    return Path(name).stem if _is_path(name) else name


def _resolve(name: str, base: Path | None) -> str:
    """A path relative to the suite file's directory; a name unchanged."""
    if _is_path(name) and base is not None and not Path(name).is_absolute():
        return str(base / name)
    return name


def _variant(name: str, base: Path | None, source: str) -> dict[str, object]:
    if name == NOMINAL:
        return {}
    if _is_path(name):
        path = Path(_resolve(name, base))
        text, where = _read_path(path, "variant"), str(path)
    else:
        names = overlay_names()
        if name not in names:
            raise BenchmarkError(
                f"{source}: unknown variant {name!r}; variants: {', '.join(names)} "
                "(or the path of an overlay .toml file)"
            )
        text = _presets_dir("overlays").joinpath(f"{name}.toml").read_bytes().decode("utf-8")
        where = f"variant {name!r}"
    return flatten(_read_toml(text, where))


def _controllers(value: object, source: str) -> dict[str, dict[str, object]]:
    """Label -> ``controller.*`` settings, from a list of names or a table of tables."""
    if isinstance(value, list):
        if not value or not all(isinstance(v, str) and v for v in value):
            raise BenchmarkError(f"{source}: controllers must be a list of names or a table")
        if len(set(value)) != len(value):
            raise BenchmarkError(f"{source}: controllers names one entry twice")
        return {v: {"controller.kind": v} for v in value}
    if not isinstance(value, dict) or not value:
        raise BenchmarkError(
            f"{source}: controllers must be a list of names or a table "
            '(label = {kind = "...", ...})'
        )
    out = {}
    for label, settings in value.items():
        if not isinstance(settings, dict):
            raise BenchmarkError(
                f"{source}: controllers.{label} must be a table of [controller] "
                f'settings, e.g. {label} = {{kind = "{label}"}}'
            )
        flat = flatten(settings, "controller.")
        out[label] = {"controller.kind": label, **flat}
    return out


def parse_suite(data: Mapping[str, Any], name: str, source: str, base: Path | None) -> Suite:
    """A suite from its TOML tables.

    Parameters
    ----------
    data : mapping
        The parsed file: keys of :data:`SUITE_KEYS`.
    name, source : str
        The suite's name and where it came from (for messages).
    base : Path, optional
        Directory that relative trajectory and variant paths are read from.

    Raises
    ------
    BenchmarkError
        An unknown key, a missing or malformed list, an unknown variant, a baseline that
        is not one of the controllers.
    """
    unknown = [k for k in data if k not in SUITE_KEYS]
    if unknown:
        raise BenchmarkError(
            f"{source}: unknown key {', '.join(map(repr, unknown))}; allowed: "
            f"{', '.join(SUITE_KEYS)}"
        )
    trajectories = {}
    for t in _string_list(data, "trajectories", source):
        label = _label(t)
        if label in trajectories:
            raise BenchmarkError(f"{source}: two trajectories are both named {label!r}")
        trajectories[label] = _resolve(t, base)
    variants = {}
    for v in _string_list(data, "variants", source):
        label = _label(v)
        if label in variants:
            raise BenchmarkError(f"{source}: two variants are both named {label!r}")
        variants[label] = _variant(v, base, source)
    controllers = _controllers(data.get("controllers", list(DEFAULT_CONTROLLERS)), source)
    baseline = data.get("baseline", DEFAULT_BASELINE)
    if not isinstance(baseline, str) or baseline not in controllers:
        raise BenchmarkError(
            f"{source}: baseline {baseline!r} is not one of its controllers: "
            f"{', '.join(controllers)}"
        )
    numbers = {}
    for key, default, low in (("seeds", DEFAULT_SEEDS, 1), ("seed_base", 0, 0)):
        value = data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise BenchmarkError(f"{source}: {key} must be an integer >= {low} (got {value!r})")
        numbers[key] = value
    overrides = data.get("overrides", {})
    if not isinstance(overrides, dict):
        raise BenchmarkError(f"{source}: overrides must be a table of dotted keys")
    tune_params = _tune_params(data.get("tune_params", {}), controllers, source)
    description = data.get("description", "")
    return Suite(
        name=name,
        source=source,
        description=str(description),
        trajectories=MappingProxyType(trajectories),
        variants=MappingProxyType(variants),
        controllers=MappingProxyType(controllers),
        baseline=baseline,
        seeds=numbers["seeds"],
        seed_base=numbers["seed_base"],
        overrides=MappingProxyType(flatten(overrides)),
        tune_params=MappingProxyType(tune_params),
    )


def _tune_params(
    value: object, controllers: Mapping[str, object], source: str
) -> dict[str, tuple[str, ...]]:
    """Label -> its tuning ranges, from ``tune_params = {label = ["KEY=LO:HI", …]}`` (the
    ranges themselves are read when a tuned benchmark is planned)."""
    if not isinstance(value, dict):
        raise BenchmarkError(f'{source}: tune_params must be a table: label = ["KEY=LO:HI", ...]')
    out = {}
    for label, ranges in value.items():
        if label not in controllers:
            raise BenchmarkError(
                f"{source}: tune_params.{label}: not one of its controllers: "
                f"{', '.join(controllers)}"
            )
        if (
            not isinstance(ranges, list)
            or not ranges
            or not all(isinstance(r, str) for r in ranges)
        ):
            raise BenchmarkError(
                f"{source}: tune_params.{label} must be a non-empty list of "
                '"KEY=LO:HI[:log][:int]" strings'
            )
        out[label] = tuple(ranges)
    return out


def load_suite(name_or_path: str | os.PathLike = DEFAULT_SUITE) -> Suite:
    """Read a shipped suite by name or a suite file by path.

    Parameters
    ----------
    name_or_path : str or path
        A name of :func:`suite_names`, or a path (ends in ``.toml`` or holds a path
        separator); relative trajectory and variant paths in a file are read from its
        directory.

    Raises
    ------
    BenchmarkError
        An unknown suite (the message lists the shipped ones), an unreadable file, or as
        :func:`parse_suite`.
    """
    text_name = os.fspath(name_or_path)
    if isinstance(name_or_path, os.PathLike) or _is_path(text_name):
        path = Path(text_name)
        data = _read_toml(_read_path(path, "suite"), str(path))
        return parse_suite(data, path.stem, str(path), path.parent)
    names = suite_names()
    if text_name not in names:
        raise BenchmarkError(
            f"unknown suite {text_name!r}; suites: {', '.join(names)} "
            "(or the path of a suite .toml file)"
        )
    text = _presets_dir("suites").joinpath(f"{text_name}.toml").read_bytes().decode("utf-8")
    source = f"suite {text_name!r}"
    return parse_suite(_read_toml(text, source), text_name, source, None)


# ---------------------------------------------------------------------------------------
# Plans


def package_available(package: str) -> bool:
    """Whether an optional package can be imported (without importing it)."""
    return importlib.util.find_spec(package) is not None


def available_key_metrics() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(:data:`KEY_METRICS` this version computes, those it does not), both in order."""
    have = tuple(m for m in KEY_METRICS if m in METRIC_INDEX)
    return have, tuple(m for m in KEY_METRICS if m not in METRIC_INDEX)


@dataclass(frozen=True)
class BenchmarkCell:
    """One trajectory under one variant; ``name`` is ``<trajectory>-<variant>``."""

    name: str
    trajectory: str
    variant: str


@dataclass(frozen=True, eq=False)
class BenchmarkPlan:
    """The validated scenarios of a benchmark: every cell × controller, and the seeds.

    Attributes
    ----------
    suite : Suite
    cells : tuple of BenchmarkCell
        In suite order (trajectories, then variants, the last varying fastest).
    controllers : Mapping[str, Mapping[str, object]]
        Label -> settings of the controllers that run, in the order asked for.
    baseline : str
    seeds : ndarray of int64, shape (N,)
        ``seed_base + 0 … seed_base + N - 1``, the same in every cell and for every
        controller.
    scenarios : Mapping[tuple[str, str], Scenario]
        (cell name, controller label) -> its scenario.
    skipped : Mapping[str, str]
        Controllers left out, each with the reason (an optional package is missing).
    key_metrics : tuple of str
        The :data:`KEY_METRICS` this version computes.
    missing_metrics : tuple of str
        Those it does not (left out of the leaderboard).
    tuning : Mapping[str, Any]
        Empty, or the record of the tuning that set the controllers' gains
        (:func:`neurotrack.experiments.tuned.tuned_plan`).
    """

    suite: Suite
    cells: tuple[BenchmarkCell, ...]
    controllers: Mapping[str, Mapping[str, object]]
    baseline: str
    seeds: np.ndarray
    scenarios: Mapping[tuple[str, str], Scenario]
    skipped: Mapping[str, str]
    key_metrics: tuple[str, ...]
    missing_metrics: tuple[str, ...]
    tuning: Mapping[str, Any] = field(default_factory=_empty)

    @property
    def cell_names(self) -> list[str]:
        return [c.name for c in self.cells]

    @property
    def controller_names(self) -> list[str]:
        return list(self.controllers)

    @property
    def n_runs(self) -> int:
        """Runs in all: cells × controllers × seeds."""
        return len(self.cells) * len(self.controllers) * int(self.seeds.size)

    def scenario(self, cell: str, controller: str) -> Scenario:
        """The scenario of one cell and controller (its ``sim.seed`` is not used)."""
        return self.scenarios[(cell, controller)]

    def manifest(self) -> dict:
        """The settings of the benchmark, as ``benchmark.json`` records them."""
        return {
            "neurotrack_benchmark": MANIFEST_FORMAT,
            "suite": self.suite.name,
            "source": self.suite.source,
            "description": self.suite.description,
            "trajectories": dict(self.suite.trajectories),
            "variants": {k: dict(v) for k, v in self.suite.variants.items()},
            "overrides": dict(self.suite.overrides),
            "cells": [
                {"name": c.name, "trajectory": c.trajectory, "variant": c.variant}
                for c in self.cells
            ],
            "controllers": {k: dict(v) for k, v in self.controllers.items()},
            "skipped_controllers": dict(self.skipped),
            "baseline": self.baseline,
            "seeds": {
                "count": int(self.seeds.size),
                "first": int(self.seeds[0]),
                "last": int(self.seeds[-1]),
                "common_random_numbers": "every cell and every controller runs these "
                "seeds; each noise source draws from SeedSequence(seed, spawn_key=(source, "
                "part)), so in a seed every controller sees the same noise",
            },
            "primary_metric": PRIMARY_METRIC,
            "key_metrics": list(self.key_metrics),
            "metrics_not_computed": list(self.missing_metrics),
            "confidence": CONFIDENCE,
            "statistics": "per cell, controller and metric over the seeds with a finite "
            "value: mean and one-sample t interval; paired difference to the baseline over "
            "the seeds where both are finite, with its paired t interval (scipy.stats.t); "
            "n < 2 gives no interval; per comparison, no multiplicity correction; ranks "
            "by mean, NaN last, ties by name",
            "scenarios_sha256": {
                c.name: {
                    k: hashlib.sha256(
                        scenario_to_toml(self.scenario(c.name, k)).encode("utf-8")
                    ).hexdigest()
                    for k in self.controllers
                }
                for c in self.cells
            },
            **({"tuning": dict(self.tuning)} if self.tuning else {}),
        }


def _select(suite: Suite, names: Sequence[str] | None) -> dict[str, Mapping[str, object]]:
    """The controllers asked for: labels of the suite, or any registered kind by name."""
    if names is None:
        return dict(suite.controllers)
    # A Python controller needs a spec: it can only come from a suite's table.
    kinds = [k for k in CONTROLLER.names if k != "python"]
    allowed = list(suite.controllers) + [k for k in kinds if k not in suite.controllers]
    names = [n.strip() for n in names]
    if not names or any(not n for n in names):
        raise BenchmarkError(
            f"--controllers: expected a comma-separated list of {', '.join(allowed)}"
        )
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise BenchmarkError(
            f"--controllers: unknown {', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}"
        )
    if len(set(names)) != len(names):
        raise BenchmarkError("--controllers: a controller is named twice")
    return {n: suite.controllers.get(n, {"controller.kind": n}) for n in names}


def plan_benchmark(
    suite: Suite,
    controllers: Sequence[str] | None = None,
    *,
    seeds: int | None = None,
    seed_base: int | None = None,
    baseline: str | None = None,
) -> BenchmarkPlan:
    """Validate every cell × controller scenario of a suite.

    A cell's scenario is its trajectory preset, then its variant's overrides, then the
    suite's overrides, then the controller's settings (``controller.kind`` and any
    other ``controller.*`` key of its table), each step through
    :func:`neurotrack.scenario.with_overrides`.

    Parameters
    ----------
    suite : Suite
    controllers : sequence of str, optional
        Labels of the suite's controllers, or registered kinds (default: the suite's).
    seeds : int, optional
        Seeds per cell (default: the suite's).
    seed_base : int, optional
        First seed (default: the suite's).
    baseline : str, optional
        The controller the others are compared with (default: the suite's).

    Returns
    -------
    BenchmarkPlan
        Controllers whose optional package is missing (mpc without osqp) are left out
        and listed in ``skipped``.

    Raises
    ------
    BenchmarkError
        An unknown or repeated controller, a baseline not among the controllers or
        skipped, seeds < 1, seed_base < 0, or a cell that is not a valid scenario (the
        message names the cell and controller).
    """
    n_seeds = suite.seeds if seeds is None else int(seeds)
    first = suite.seed_base if seed_base is None else int(seed_base)
    if n_seeds < 1:
        raise BenchmarkError(f"--seeds must be >= 1 (got {n_seeds})")
    if first < 0:
        raise BenchmarkError(f"--seed-base must be >= 0 (got {first})")
    if first + n_seeds > SEED_LIMIT:
        raise BenchmarkError(
            f"--seed-base {first} with --seeds {n_seeds}: the seeds must stay below "
            f"2**62 = {SEED_LIMIT} (the range of sim.seed)"
        )
    chosen = _select(suite, controllers)
    base = suite.baseline if baseline is None else baseline
    if base not in chosen:
        raise BenchmarkError(
            f"--baseline {base}: not one of the controllers; controllers: {', '.join(chosen)}"
        )
    skipped = {}
    for label, settings in chosen.items():
        need = NEEDS.get(str(settings.get("controller.kind")))
        if need is not None and not package_available(need[0]):
            skipped[label] = (
                f"controller {label} left out: it needs the {need[0]} package ({need[1]})"
            )
    if base in skipped:
        raise BenchmarkError(f"the baseline {skipped[base]}; choose another --baseline")
    running = {k: MappingProxyType(dict(v)) for k, v in chosen.items() if k not in skipped}
    cells, scenarios = [], {}
    for t_label, trajectory in suite.trajectories.items():
        try:
            preset = load_scenario(trajectory)
        except ScenarioError as exc:
            raise BenchmarkError(f"{suite.source}: trajectory {t_label}: {exc}") from None
        for v_label, overlay in suite.variants.items():
            cell = BenchmarkCell(f"{t_label}-{v_label}", t_label, v_label)
            where = f"{suite.source}: cell {cell.name}"
            try:
                variant = with_overrides(preset, {**overlay, **suite.overrides}, where)
            except ScenarioError as exc:
                raise BenchmarkError(str(exc)) from None
            for label, settings in running.items():
                try:
                    scenarios[(cell.name, label)] = with_overrides(
                        variant, settings, f"{where}, controller {label}"
                    )
                except ScenarioError as exc:
                    raise BenchmarkError(str(exc)) from None
            cells.append(cell)
    have, missing = available_key_metrics()
    return BenchmarkPlan(
        suite=suite,
        cells=tuple(cells),
        controllers=MappingProxyType(running),
        baseline=base,
        seeds=first + np.arange(n_seeds, dtype=np.int64),
        scenarios=MappingProxyType(scenarios),
        skipped=MappingProxyType(skipped),
        key_metrics=have,
        missing_metrics=missing,
    )


# ---------------------------------------------------------------------------------------
# Results


def _short(x: float) -> str:
    """A number as the Markdown leaderboard shows it: 4 significant digits, ``—`` for NaN."""
    return "—" if math.isnan(x) else format(x, ".4g")


def _percent() -> str:
    return f"{CONFIDENCE * 100:g} %"


def _with_interval(s: Interval) -> str:
    if math.isnan(s.mean):
        return "—"
    if math.isnan(s.low):
        return _short(s.mean)
    return f"{_short(s.mean)} [{_short(s.low)}, {_short(s.high)}]"


def _tuning_lines(tuning: Mapping[str, Any]) -> list[str]:
    """The leaderboard's section on how the controllers were tuned; none if they were not."""
    if not tuning:
        return []
    seeds = tuning["tuning_seeds"]
    lines = [
        "",
        "## Tuning",
        "",
        f"Every controller was tuned first with the same budget: {tuning['trials']} trials "
        f"of the {tuning['sampler']} sampler (seed {tuning['sampler_seed']}), each running "
        f"the tuning seeds {seeds[0]} to {seeds[1]} in every cell, minimising the "
        f"{tuning['statistic']} {tuning['objective']} over all those runs; the tuning seeds "
        "are not among the seeds above, so these tables are a held-out evaluation. Each "
        "controller was tuned on its own gains only; the torque law, the actuator and the "
        "bounds are the same for all.",
        "",
        f"| controller | best trial | {tuning['objective']} ({tuning['statistic']}, tuning) "
        "| tuned values |",
        "|---|---:|---:|---|",
    ]
    for label, entry in tuning["controllers"].items():
        values = ", ".join(f"{k} = {_short(float(v))}" for k, v in entry["values"].items())
        lines.append(
            f"| {label} | {entry['best_trial']} | {_short(float(entry['objective_value']))} "
            f"| {values} |"
        )
    return lines


@dataclass(frozen=True, eq=False)
class BenchmarkResult:
    """Every run of a benchmark.

    Attributes
    ----------
    plan : BenchmarkPlan
    metrics : ndarray, shape (n_cells, n_controllers, n_seeds, len(METRIC_NAMES))
        NaN where a metric is undefined and for a diverged run.
    diverged : ndarray of bool, shape (n_cells, n_controllers, n_seeds)
    seconds : Mapping[str, float]
        Wall time of each controller's runs, s.
    total_seconds : float
        Wall time of all the runs, s. Timings are only in ``benchmark.json`` and on the
        console, never in the tables.
    where : str
        Where the runs ran ("in this process", "on 2 worker processes", ...).
    """

    plan: BenchmarkPlan
    metrics: np.ndarray
    diverged: np.ndarray
    seconds: Mapping[str, float]
    total_seconds: float
    where: str = ""

    def metric(self, name: str) -> np.ndarray:
        """One metric of every run, shape (n_cells, n_controllers, n_seeds)."""
        try:
            return self.metrics[..., METRIC_INDEX[name]]
        except KeyError:
            raise KeyError(f"no metric {name!r}; metrics: {', '.join(METRIC_NAMES)}") from None

    @functools.cached_property
    def leaderboard(self) -> tuple[LeaderboardRow, ...]:
        """:func:`leaderboard_rows` of the key metrics."""
        plan = self.plan
        columns = [METRIC_INDEX[m] for m in plan.key_metrics]
        return tuple(
            leaderboard_rows(
                plan.cell_names,
                plan.controller_names,
                plan.baseline,
                plan.key_metrics,
                self.metrics[..., columns],
                self.diverged,
            )
        )

    def row(self, cell: str, controller: str, metric: str) -> LeaderboardRow:
        """The leaderboard row of one cell, controller and metric."""
        return self._rows[(cell, controller, metric)]

    @functools.cached_property
    def _rows(self) -> dict[tuple[str, str, str], LeaderboardRow]:
        return {(r.cell, r.controller, r.metric): r for r in self.leaderboard}

    def ranks(self, metric: str = PRIMARY_METRIC) -> np.ndarray:
        """Rank of each controller by ``metric`` in each cell, int, shape
        (n_controllers, n_cells)."""
        plan = self.plan
        return np.array(
            [[self.row(c, k, metric).rank for c in plan.cell_names] for k in plan.controller_names],
            dtype=int,
        )

    def runs_csv(self) -> str:
        """The text of ``benchmark.csv``: one row per cell, controller and seed (in plan
        order, seeds ascending): cell, controller, seed, diverged, every metric."""
        rows = []
        for i, cell in enumerate(self.plan.cell_names):
            for k, controller in enumerate(self.plan.controller_names):
                rows += run_rows(
                    [cell, controller], self.plan.seeds, self.diverged[i, k], self.metrics[i, k]
                )
        return csv_text(["cell", "controller", "seed", "diverged", *METRIC_NAMES], rows)

    def leaderboard_csv(self) -> str:
        """The text of ``leaderboard.csv`` (:data:`LEADERBOARD_COLUMNS`)."""
        return csv_text(LEADERBOARD_COLUMNS, [r.cells() for r in self.leaderboard])

    def leaderboard_md(self) -> str:
        """The text of ``leaderboard.md``: the ranks by the primary metric in every cell,
        then per cell a table of every key metric sorted by rank."""
        plan = self.plan
        n = int(plan.seeds.size)
        b = plan.baseline
        lines = [
            f"# Benchmark: suite {plan.suite.name}",
            "",
            f"{n} seeds per cell, {int(plan.seeds[0])} to {int(plan.seeds[-1])}, the same for "
            "every controller and every cell (common random numbers). Each entry is the mean "
            f"over the seeds with a finite value and its {_percent()} t interval "
            f"[low, high]; Δ is the paired difference to the baseline, {b}, over the seeds "
            f"where both are finite, with its {_percent()} paired t interval. The "
            "intervals hold for one comparison each: there is no correction for the many "
            "comparisons of this page. Lower is better for every metric; the controllers "
            f"are ranked by the mean {PRIMARY_METRIC}, ties by name. A diverged run counts "
            "in `diverged` and has no metrics.",
        ]
        if plan.missing_metrics:
            lines += ["", f"Not computed by this version: {', '.join(plan.missing_metrics)}."]
        if any(s.get("controller.kind") == "pure_pursuit" for s in plan.controllers.values()):
            lines += [
                "",
                "pure_pursuit's velocity_jump is that of its command filter's output: the "
                "filter (a lag τ_f) is part of the controller and smooths its start-up jump.",
            ]
        lines += _tuning_lines(plan.tuning)
        ranks = self.ranks()
        mean_rank = ranks.mean(axis=1)
        lines += [
            "",
            f"## Ranks by {PRIMARY_METRIC}",
            "",
            "| controller | " + " | ".join(plan.cell_names) + " | mean rank |",
            "|---|" + "---:|" * (len(plan.cells) + 1),
        ]
        names = plan.controller_names
        order = sorted(range(len(names)), key=lambda j: (mean_rank[j], names[j]))
        for j in order:
            lines.append(
                f"| {names[j]} | "
                + " | ".join(str(r) for r in ranks[j])
                + f" | {_short(float(mean_rank[j]))} |"
            )
        for cell in plan.cell_names:
            lines += ["", f"## {cell}", ""]
            header = ["rank", "controller"]
            for m in plan.key_metrics:
                header += [
                    f"{m} {METRIC_UNITS[m]} ({_percent()} CI)",
                    f"Δ {m} vs {b} ({_percent()} CI)",
                ]
            settle = "settling_time" in plan.key_metrics
            header += ["diverged"] + (["never settled"] if settle else [])
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|---:|---|" + "---:|" * (len(header) - 2))
            by_rank = sorted(names, key=lambda k: self.row(cell, k, PRIMARY_METRIC).rank)
            for k in by_rank:
                first = self.row(cell, k, PRIMARY_METRIC)
                row = [str(first.rank), k]
                for m in plan.key_metrics:
                    r = self.row(cell, k, m)
                    row += [_with_interval(r.stats), "—" if k == b else _with_interval(r.diff)]
                row.append(str(first.diverged))
                if settle:
                    s = self.row(cell, k, "settling_time")
                    row.append(str(n - first.diverged - s.stats.n))
                lines.append("| " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"

    def summary(self) -> dict:
        """The content of ``benchmark.json``: the plan's settings, the divergence counts,
        where the runs ran and how long they took."""
        plan = self.plan
        return {
            **plan.manifest(),
            "diverged": {
                cell: {k: int(np.sum(self.diverged[i, j])) for j, k in enumerate(plan.controllers)}
                for i, cell in enumerate(plan.cell_names)
            },
            "where": self.where,
            "timings": {
                "unit": "s",
                "controllers": dict(self.seconds),
                "total": self.total_seconds,
            },
        }


def run_benchmark(
    plan: BenchmarkPlan,
    *,
    workers: int | None = None,
    chunk: int = DEFAULT_CHUNK,
    cluster: str | None = None,
    connect_timeout: float = 10.0,
    threads: int | None = None,
    on_start: Callable[[str, int], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> BenchmarkResult:
    """Run every cell × controller of a plan over its seeds.

    The controllers run one after the other, each as its own set of tasks
    (:func:`neurotrack.experiments.executor.pack_tasks`, run by a
    :class:`~neurotrack.experiments.executor.Runner`), so each one's wall time is its
    own; each task runs :func:`neurotrack.batch.simulate_batch` on explicit seeds.

    Parameters
    ----------
    plan : BenchmarkPlan
    workers : int, optional
        Local worker processes (default 1: this process, a thread on every core).
    chunk : int
        Largest number of robots per task.
    cluster : str, optional
        Address of a Dask scheduler; the tasks run there.
    connect_timeout : float
        Seconds to wait for the scheduler.
    threads : int, optional
        Threads per task.
    on_start : callable, optional
        Called with (controller label, its number of runs) as each controller starts.
    on_progress : callable, optional
        Called with the number of runs of each finished piece.
    clock : callable
        The wall clock, s.

    Returns
    -------
    BenchmarkResult
        The metrics are the same, bit for bit, for every ``workers``, ``chunk``,
        ``threads`` and cluster (run i of a batch equals its single run).

    Raises
    ------
    BenchmarkError
        ``chunk`` < 1; as :class:`~neurotrack.experiments.executor.Runner`.
    WorkerError
        The cluster cannot be reached, or a worker or task failed.
    """
    if chunk < 1:
        raise BenchmarkError(f"chunk must be >= 1 (got {chunk})")
    cells, names, seeds = plan.cell_names, plan.controller_names, plan.seeds
    shape = (len(cells), len(names), int(seeds.size))
    metrics = np.full((*shape, len(METRIC_NAMES)), np.nan)
    diverged = np.zeros(shape, dtype=bool)
    filled = np.zeros(shape, dtype=bool)
    seconds: dict[str, float] = {}
    where = ""
    started = clock()
    # One compiled loop for every controller and cell (numba compiles one per combination of
    # the loop's optional features otherwise, some 40-50 s each on a cold cache).
    features = loop_features(plan.scenario(cell, name) for name in names for cell in cells)
    for k, name in enumerate(names):
        owners = [
            (i, scenario_to_toml(plan.scenario(cell, name)), seeds) for i, cell in enumerate(cells)
        ]
        tasks = pack_tasks(owners, chunk)
        t0 = clock()
        if on_start is not None:
            on_start(name, len(cells) * int(seeds.size))
        with Runner(workers, cluster, connect_timeout, threads) as runner:
            where = where or runner.describe(len(tasks))
            for index, outputs in runner.run(tasks, None, features):
                for piece, output in zip(tasks[index], outputs, strict=True):
                    rows = slice(piece.start, piece.start + len(piece.seeds))
                    if not np.array_equal(output["seeds"], seeds[rows]):
                        raise RuntimeError("a task returned other seeds than asked for")
                    metrics[piece.owner, k, rows] = output["metrics"]
                    diverged[piece.owner, k, rows] = output["diverged"]
                    filled[piece.owner, k, rows] = True
                    if on_progress is not None:
                        on_progress(len(piece.seeds))
        seconds[name] = clock() - t0
    if not filled.all():
        raise RuntimeError("the tasks did not return every run")
    total = clock() - started
    return BenchmarkResult(plan, metrics, diverged, MappingProxyType(seconds), total, where)
