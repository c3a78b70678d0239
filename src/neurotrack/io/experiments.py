"""The directories of a Monte Carlo and of a sweep, with their figures.

Monte Carlo (:func:`write_montecarlo`), written in one piece
(:func:`neurotrack.atomic.atomic_directory`)::

    OUT/runs.csv        one row per run: seed, diverged, every metric
    OUT/runs.parquet    the same table, when pyarrow is installed
    OUT/summary.json    per metric: count (finite values), mean, std, min, max,
                        p5, p25, p50, p75, p95; NaNs (undefined, diverged) ignored
    OUT/bands.csv       per kept time: position-error p5/p50/p95, mean NEES and
                        its 95 % χ² band
    OUT/scenario.toml   the resolved scenario
    OUT/neurotrack.json the mark of a Monte Carlo directory (neurotrack.outputs)
    OUT/figures/        mc_histograms, mc_error_band, mc_nees (.png)

Sweep (:func:`write_sweep`): the cells and tables of
:func:`neurotrack.experiments.run_sweep`, then::

    OUT/figures/        sweep_<metric>.png: a heat map (two grid keys) or a
                        line plot with error bars (one key)
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from neurotrack.atomic import atomic_directory, json_value
from neurotrack.experiments.montecarlo import MonteCarloResult, montecarlo_runs_csv
from neurotrack.experiments.sweep import (
    SweepOutcome,
    SweepPlan,
    SweepResult,
    check_metric,
    run_sweep,
)
from neurotrack.experiments.tables import csv_text, float_text, write_parquet
from neurotrack.layout import METRIC_NAMES
from neurotrack.outputs import claim, mark, remove
from neurotrack.plots import save_montecarlo_figures, save_sweep_figures
from neurotrack.scenario import scenario_to_toml


def write_montecarlo(
    mc: MonteCarloResult, out_dir: str | os.PathLike, figures: bool = True, force: bool = False
) -> Path:
    """Write a Monte Carlo's files (see the module docstring) into ``out_dir`` at once.

    Parameters
    ----------
    mc : neurotrack.experiments.MonteCarloResult
    out_dir : path
        Replaced as a whole (an absent path, an empty directory or a Monte Carlo
        directory: :func:`neurotrack.outputs.claim`); nothing is left half-written on a
        failure.
    figures : bool
        Draw ``figures/`` too.
    force : bool
        Replace whatever is at ``out_dir``.

    Returns
    -------
    Path
        ``out_dir``.
    """
    p5, p50, p95 = mc.error_band()
    mean, lo, hi, count = mc.nees_band()
    bands = [
        [float_text(v) for v in row[:-1]] + [str(int(row[-1]))]
        for row in zip(mc.t, p5, p50, p95, mean, lo, hi, count, strict=True)
    ]
    summary = {k: v for k, v in mc.summary().items() if k != "metrics"}
    summary["metrics"] = {
        name: {k: json_value(v) for k, v in stats.items()}
        for name, stats in mc.summary()["metrics"].items()
    }
    claim(out_dir, "montecarlo", force)
    with atomic_directory(out_dir) as tmp:
        mark(tmp, "montecarlo")
        (tmp / "runs.csv").write_text(montecarlo_runs_csv(mc), encoding="utf-8")
        write_parquet(
            tmp / "runs.parquet",
            {
                "seed": mc.seeds,
                "diverged": mc.diverged,
                **{name: mc.metrics[:, j] for j, name in enumerate(METRIC_NAMES)},
            },
        )
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        (tmp / "bands.csv").write_text(
            csv_text(
                [
                    "t",
                    "position_error_p5",
                    "position_error_p50",
                    "position_error_p95",
                    "nees_mean",
                    "nees_lo95",
                    "nees_hi95",
                    "nees_runs",
                ],
                bands,
            ),
            encoding="utf-8",
        )
        (tmp / "scenario.toml").write_text(scenario_to_toml(mc.scenario), encoding="utf-8")
        if figures:
            save_montecarlo_figures(mc, tmp / "figures")
    return Path(out_dir)


def write_sweep_figures(result: SweepResult, out_dir: str | os.PathLike, metric: str) -> list[Path]:
    """Draw ``out_dir/figures/sweep_<metric>.png`` for a grid of one or two keys.

    Parameters
    ----------
    result : neurotrack.experiments.SweepResult
    out_dir : path
        The sweep's directory; its ``figures/`` is replaced as a whole.
    metric : str
        The metric drawn (a name of :data:`neurotrack.layout.METRIC_NAMES`).

    Returns
    -------
    list of Path
        The figures written; none for a grid of three keys or more.
    """
    if len(result.plan.keys) > 2:
        return []
    figures_dir = Path(out_dir) / "figures"
    with atomic_directory(figures_dir) as tmp:
        written = save_sweep_figures(result, tmp, metric)
    return [figures_dir / p.name for p in written]


def write_sweep(
    plan: SweepPlan,
    out_dir: str | os.PathLike,
    *,
    metric: str = "position_rmse",
    figures: bool = True,
    force: bool = False,
    **options,
) -> SweepOutcome:
    """Run a sweep's unfinished cells, write its tables, then draw its figure.

    Parameters
    ----------
    plan : neurotrack.experiments.SweepPlan
    out_dir : path
        As for :func:`neurotrack.experiments.run_sweep`.
    metric : str
        The metric of the figure.
    figures : bool
        Draw ``figures/sweep_<metric>.png`` (for a grid of one or two keys).
    force : bool
        Remove what is at ``out_dir`` first, whatever it is (a sweep there starts over);
        without it, ``out_dir`` must be absent, empty or a sweep directory
        (:func:`neurotrack.outputs.claim`).
    **options
        The keyword arguments of :func:`neurotrack.experiments.run_sweep` (workers,
        chunk, cluster, connect_timeout, threads, on_start, on_progress, on_cell).

    Returns
    -------
    neurotrack.experiments.SweepOutcome
        With the figures written.

    Raises
    ------
    SweepError
        An unknown ``metric`` (before anything is run or written), or as
        :func:`neurotrack.experiments.run_sweep`.
    WorkerError
        As :func:`neurotrack.experiments.run_sweep`.
    """
    check_metric(metric)
    claim(out_dir, "sweep", force)
    if force and (Path(out_dir).exists() or Path(out_dir).is_symlink()):
        remove(out_dir)
    outcome = run_sweep(plan, out_dir, **options)
    if not figures:
        return outcome
    return dataclasses.replace(
        outcome, figures=write_sweep_figures(outcome.result, out_dir, metric)
    )
