"""Figures of a controller benchmark (:mod:`neurotrack.experiments.benchmark`): per cell the
distribution of each key metric by controller, a forest plot of the paired differences to
the baseline per key metric, and a heat map of the ranks; :func:`save_benchmark_figures`.

=========================  ==========================================================
file stem                  figure
=========================  ==========================================================
ranks                      rank by the primary metric, controllers × cells, each
                           square annotated with the controller's mean
forest_<metric>            paired difference to the baseline with its 95 % interval,
                           every cell and controller, for one key metric
distributions_<cell>       one axes per key metric: a box per controller (quartiles,
                           whiskers at 1.5 IQR) over the seeds, and the seeds as dots
=========================  ==========================================================
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from neurotrack.experiments.benchmark import PRIMARY_METRIC, BenchmarkResult
from neurotrack.layout import METRIC_UNITS
from neurotrack.plots.style import DPI, save_figure

_COLUMNS = 4
"""Axes per row of a distributions figure."""


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _colour(k: int) -> str:
    return f"C{k % 10}"


def figure_benchmark_distributions(result: BenchmarkResult, cell: str) -> Figure:
    """The spread over the seeds of each key metric, by controller, in one cell.

    One axes per key metric (four to a row): per controller a box (median, quartiles,
    whiskers at 1.5 IQR, no fliers) of its finite values and every finite value as a
    dot, spread evenly across the box's width in seed order (no random jitter, so the
    figure is the same on every run). An axes whose metric has no finite value holds a
    note instead.

    Parameters
    ----------
    result : neurotrack.experiments.benchmark.BenchmarkResult
    cell : str
        A cell name of the plan.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plan = result.plan
    i = plan.cell_names.index(cell)
    names = plan.controller_names
    metrics = plan.key_metrics
    rows = max(1, math.ceil(len(metrics) / _COLUMNS))
    fig = _figure(11.0, 2.9 * rows + 0.6)
    axes = fig.subplots(rows, _COLUMNS, squeeze=False).ravel()
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    positions = np.arange(len(names), dtype=float)
    for ax, metric in zip(axes, metrics, strict=False):
        ax.grid(True, axis="y", alpha=0.3)
        values = result.metric(metric)[i]
        finite = [v[np.isfinite(v)] for v in values]
        drawn = [k for k, v in enumerate(finite) if v.size]
        if drawn:
            ax.boxplot(
                [finite[k] for k in drawn],
                positions=positions[drawn],
                widths=0.6,
                showfliers=False,
                medianprops={"color": "k"},
            )
            for k in drawn:
                spread = np.linspace(-0.2, 0.2, finite[k].size) if finite[k].size > 1 else [0.0]
                ax.plot(
                    positions[k] + np.asarray(spread),
                    finite[k],
                    ".",
                    color=_colour(k),
                    ms=3,
                    alpha=0.6,
                )
        else:
            ax.text(
                0.5,
                0.5,
                "no finite values",
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="0.3",
            )
        ax.set_xticks(positions, names, rotation=30, ha="right", fontsize="small")
        ax.set_xlim(-0.6, len(names) - 0.4)
        ax.tick_params(axis="y", labelsize="small")
        ax.set_title(f"{metric} ({METRIC_UNITS[metric]})", fontsize="small")
    fig.suptitle(f"Benchmark {plan.suite.name}: {cell}, {int(plan.seeds.size)} seeds")
    return fig


def figure_benchmark_forest(result: BenchmarkResult, metric: str = PRIMARY_METRIC) -> Figure:
    """Paired differences of one metric to the baseline, every cell and controller.

    One row per cell and non-baseline controller, grouped by cell (top to bottom in plan
    order): a dot at the mean difference and a bar over its 95 % paired t interval, one
    colour per controller; a vertical line at 0 (no difference). A difference without
    an interval (fewer than two pairs) is a hollow dot; one without a value is left out.

    Parameters
    ----------
    result : neurotrack.experiments.benchmark.BenchmarkResult
    metric : str
        One of the plan's key metrics.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plan = result.plan
    others = [k for k in plan.controller_names if k != plan.baseline]
    colour = {k: _colour(plan.controller_names.index(k)) for k in others}
    n_rows = len(plan.cells) * max(1, len(others))
    fig = _figure(7.0, min(40.0, max(3.0, 0.22 * n_rows + 1.4)))
    ax = fig.subplots()
    ax.grid(True, axis="x", alpha=0.3)
    ax.axvline(0.0, color="0.3", lw=0.8)
    y, centres, labelled = 0.0, [], set()
    for cell in plan.cell_names:
        top = y
        for k in others:
            d = result.row(cell, k, metric).diff
            label = k if k not in labelled else None
            if not math.isnan(d.mean):
                labelled.add(k)
                if math.isnan(d.low):
                    ax.plot(d.mean, -y, "o", mfc="none", color=colour[k], label=label)
                else:
                    ax.errorbar(
                        d.mean,
                        -y,
                        xerr=[[d.mean - d.low], [d.high - d.mean]],
                        fmt="o",
                        ms=4,
                        color=colour[k],
                        capsize=2,
                        label=label,
                    )
            y += 1.0
        centres.append(-(top + y - 1.0) / 2)
        y += 0.6
    ax.set_yticks(centres, plan.cell_names, fontsize="small")
    ax.set_ylim(-y + 0.4, 0.8)
    ax.set_xlabel(f"Δ {metric} vs {plan.baseline} ({METRIC_UNITS[metric]}), 95 % paired CI")
    ax.set_title(
        f"Benchmark {plan.suite.name}: paired differences, {int(plan.seeds.size)} seeds",
        fontsize="medium",
    )
    if labelled:
        ax.legend(loc="best", fontsize="small")
    return fig


def figure_benchmark_ranks(result: BenchmarkResult, metric: str = PRIMARY_METRIC) -> Figure:
    """Rank of each controller by ``metric`` in each cell, as a heat map.

    Rows are the controllers, columns the cells, in plan order; one colour per rank
    (a discrete colour map, rank 1 darkest) and each square annotated with the
    controller's mean of the metric in that cell.

    Parameters
    ----------
    result : neurotrack.experiments.benchmark.BenchmarkResult
    metric : str
        One of the plan's key metrics (default: the primary metric).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plan = result.plan
    names, cells = plan.controller_names, plan.cell_names
    ranks = result.ranks(metric)
    n = len(names)
    # Rank 1 the dark end of viridis, the last rank the bright end.
    colours = ListedColormap(colormaps["viridis"](np.linspace(0.0, 0.9, max(n, 1))))
    norm = BoundaryNorm(np.arange(0.5, n + 1.5), n)
    fig = _figure(max(7.0, 0.75 * len(cells) + 2.5), max(3.0, 0.45 * n + 2.2))
    ax = fig.subplots()
    image = ax.imshow(ranks, cmap=colours, norm=norm, aspect="auto", interpolation="nearest")
    for k, name in enumerate(names):
        for j, cell in enumerate(cells):
            mean = result.row(cell, name, metric).stats.mean
            ax.text(
                j,
                k,
                "—" if math.isnan(mean) else f"{mean:.3g}",
                ha="center",
                va="center",
                fontsize="x-small",
                color="w" if ranks[k, j] <= (n + 1) / 2 else "k",
            )
    ax.set_xticks(range(len(cells)), cells, rotation=45, ha="right", fontsize="small")
    ax.set_yticks(range(n), names, fontsize="small")
    bar = fig.colorbar(image, ax=ax, ticks=range(1, n + 1))
    bar.set_label("rank")
    ax.set_title(
        f"Benchmark {plan.suite.name}: rank by mean {metric} ({METRIC_UNITS[metric]}), "
        "annotated with the mean",
        fontsize="medium",
    )
    return fig


def save_benchmark_figures(result: BenchmarkResult, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``ranks.png``, ``forest_<metric>.png`` for each key metric and
    ``distributions_<cell>.png`` for each cell into ``out_dir`` (created if needed),
    each atomically.

    Returns
    -------
    list of Path
        The files written, in that order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    builders: list[tuple[str, Callable[[], Figure]]] = [
        ("ranks", functools.partial(figure_benchmark_ranks, result))
    ]
    builders += [
        (f"forest_{m}", functools.partial(figure_benchmark_forest, result, m))
        for m in result.plan.key_metrics
    ]
    builders += [
        (f"distributions_{c}", functools.partial(figure_benchmark_distributions, result, c))
        for c in result.plan.cell_names
    ]
    paths = []
    for stem, build in builders:
        fig = build()
        try:
            paths.append(save_figure(fig, out / f"{stem}.png"))
        finally:
            fig.clear()
    return paths
