"""The directory of a controller benchmark, with its figures.

:func:`write_benchmark` writes it in one piece (:func:`neurotrack.atomic.atomic_directory`)::

    OUT/benchmark.csv       one row per cell, controller and seed: cell, controller,
                            seed, diverged, every metric
    OUT/leaderboard.csv     long form, one row per cell, controller and key metric: n,
                            mean, 95 % t interval, baseline, paired difference to it
                            with its 95 % interval, rank, pairs used, diverged runs
    OUT/leaderboard.md      the ranks by the primary metric, then per cell a table of
                            the key metrics sorted by rank
    OUT/benchmark.json      the settings (suite, cells, controllers, seeds, scenario
                            digests), the diverged runs, where the runs ran, timings
    OUT/figures/            ranks, forest_<metric>, distributions_<cell> (.png)

The tables are the same bytes on every run with the same suite, controllers and seeds
(numbers as ``repr`` in the CSV files, 4 significant digits in the Markdown, a fixed
order, no dates or timings); only ``benchmark.json`` holds the timings.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from neurotrack.atomic import atomic_directory, json_value, write_atomic
from neurotrack.experiments.benchmark import BenchmarkResult
from neurotrack.outputs import claim, mark
from neurotrack.plots.benchmark import save_benchmark_figures

FILES = ("benchmark.csv", "leaderboard.csv", "leaderboard.md", "benchmark.json")
"""The files of a benchmark directory, besides ``figures/``."""


def _json_ready(x: object) -> object:
    """``x`` with every non-finite float as ``None`` (JSON has no NaN), at any depth."""
    if isinstance(x, dict):
        return {k: _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    return json_value(x)


def _texts(result: BenchmarkResult) -> dict[str, str]:
    """File name -> text of :data:`FILES`."""
    summary = json.dumps(_json_ready(result.summary()), indent=2, allow_nan=False) + "\n"
    return {
        "benchmark.csv": result.runs_csv(),
        "leaderboard.csv": result.leaderboard_csv(),
        "leaderboard.md": result.leaderboard_md(),
        "benchmark.json": summary,
    }


def write_benchmark(
    result: BenchmarkResult,
    out_dir: str | os.PathLike,
    figures: bool = True,
    in_place: bool = False,
    force: bool = False,
) -> Path:
    """Write a benchmark's files (see the module docstring) into ``out_dir``.

    Parameters
    ----------
    result : neurotrack.experiments.benchmark.BenchmarkResult
    out_dir : path
        Replaced as a whole (an absent path, an empty directory or a benchmark directory:
        :func:`neurotrack.outputs.claim`); nothing is left half-written on a failure.
    figures : bool
        Draw ``figures/`` too.
    in_place : bool
        Keep ``out_dir`` and what else it holds (a tuned benchmark's ``tuning/``, whose
        :func:`neurotrack.io.tuned.prepare_tuned_dir` claimed the directory): each file
        is replaced atomically, ``figures/`` as a whole.
    force : bool
        Replace whatever is at ``out_dir`` (not with ``in_place``).

    Returns
    -------
    Path
        ``out_dir``.
    """
    if in_place:
        out = Path(out_dir)
        for name, text in _texts(result).items():
            write_atomic(out / name, text)
        if figures:
            with atomic_directory(out / "figures") as tmp:
                save_benchmark_figures(result, tmp)
        return out
    claim(out_dir, "benchmark", force)
    with atomic_directory(out_dir) as tmp:
        mark(tmp, "benchmark")
        for name, text in _texts(result).items():
            (tmp / name).write_text(text, encoding="utf-8")
        if figures:
            save_benchmark_figures(result, tmp / "figures")
    return Path(out_dir)
