"""Monte Carlo: one scenario over seeds ``sim.seed + 0 … sim.seed + N - 1``.

:func:`run_montecarlo` runs it (on any :mod:`~neurotrack.experiments.executor`) and
gives a :class:`MonteCarloResult`; :func:`neurotrack.io.experiments.write_montecarlo`
writes its directory and figures.  A request whose memory estimate
(:func:`montecarlo_memory`) exceeds the limit of
:func:`neurotrack.experiments.executor.check_memory` is refused before anything runs.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from neurotrack.batch import BatchResult
from neurotrack.experiments.errors import SweepError
from neurotrack.experiments.executor import (
    DEFAULT_CHUNK,
    Runner,
    check_memory,
    concurrent_robots,
    pack_tasks,
    robot_bytes,
)
from neurotrack.experiments.stats import describe, nees_band
from neurotrack.experiments.tables import csv_text, run_rows
from neurotrack.layout import METRIC_NAMES, METRIC_UNITS, N_METRICS
from neurotrack.scenario import Scenario, scenario_to_toml

KEPT_ROWS = 200
"""About how many rows of each run's position error and NEES a Monte Carlo keeps."""


ROW_TEXT_BYTES = 3_500
"""Memory of one row of ``runs.csv`` while the table is made, bytes: its cells as Python
strings, then its text (3.3 kB measured with tracemalloc for 29 metrics)."""

RUN_OVERHEAD_BYTES = 400
"""Memory per run beyond its arrays and its row, bytes (measured: 355 B)."""


def default_keep_every(n_steps: int) -> int:
    """The k that keeps about :data:`KEPT_ROWS` rows of ``n_steps + 1``."""
    return max(1, round(n_steps / KEPT_ROWS))


def montecarlo_memory(n_runs: int, n_steps: int, keep_every: int, robots_at_once: int) -> int:
    """Estimated peak memory of a Monte Carlo, bytes, beyond the program's own.

    Per run, its arrays (seed, diverged, metrics and the kept position error and NEES
    rows, float64) twice (the tasks' outputs and their concatenation; the heap does not
    give the first back before ``runs.csv`` is made), its :data:`ROW_TEXT_BYTES` of
    ``runs.csv`` and :data:`RUN_OVERHEAD_BYTES`; and at most a full log for every
    robot simulated at once (:func:`neurotrack.experiments.executor.robot_bytes`).
    Measured peak resident memory, less that of a 10-run Monte Carlo, was 0.79 to 0.86
    of this for 10⁵ to 4·10⁵ runs of 21 and 201 kept rows.

    Parameters
    ----------
    n_runs : int
    n_steps : int
        Steps of each run.
    keep_every : int
        Every k-th of the ``n_steps + 1`` rows is kept.
    robots_at_once : int
        Robots simulated at the same time on this machine
        (:func:`neurotrack.experiments.executor.concurrent_robots`).
    """
    kept = n_steps // keep_every + 1
    arrays = 8 + 1 + 8 * N_METRICS + 2 * 8 * kept
    per_run = 2 * arrays + ROW_TEXT_BYTES + RUN_OVERHEAD_BYTES
    return int(n_runs) * per_run + int(robots_at_once) * robot_bytes(n_steps)


def _kept(values: np.ndarray | None) -> np.ndarray:
    # run_montecarlo always keeps rows (default_keep_every), so a Monte Carlo's are set.
    if values is None:
        raise ValueError("this Monte Carlo kept no rows")
    return values


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """The runs of a Monte Carlo: one scenario, many seeds.

    Attributes
    ----------
    batch : neurotrack.batch.BatchResult
        The runs, with their kept rows; its fields are also read through the
        properties below.
    """

    batch: BatchResult

    @property
    def scenario(self) -> Scenario:
        """The scenario every run shares (each with its own seed)."""
        return self.batch.scenario

    @property
    def seeds(self) -> np.ndarray:
        """Each run's seed, int64, shape (N,)."""
        return self.batch.seeds

    @property
    def metrics(self) -> np.ndarray:
        """Shape (N, len(METRIC_NAMES)); NaN where undefined and for a diverged run."""
        return self.batch.metrics

    @property
    def diverged(self) -> np.ndarray:
        """bool, shape (N,)."""
        return self.batch.diverged

    @property
    def t(self) -> np.ndarray:
        """Times of the kept rows, s, shape (K,)."""
        return _kept(self.batch.t)

    @property
    def position_error(self) -> np.ndarray:
        """True position tracking error √(e_D² + e_L²) at the kept rows, m, shape (N, K)."""
        return _kept(self.batch.position_error)

    @property
    def nees(self) -> np.ndarray:
        """Pose NEES at the kept rows (NaN with the oracle), shape (N, K)."""
        return _kept(self.batch.nees)

    def metric(self, name: str) -> np.ndarray:
        """One metric over the runs, shape (N,)."""
        try:
            return self.metrics[:, METRIC_NAMES.index(name)]
        except ValueError:
            raise KeyError(f"no metric {name!r}; metrics: {', '.join(METRIC_NAMES)}") from None

    def summary(self) -> dict:
        """The content of ``summary.json`` (NaN where ``json`` will write null)."""
        return {
            "scenario": self.scenario.name,
            "runs": int(self.seeds.size),
            "first_seed": int(self.seeds[0]),
            "diverged": int(np.sum(self.diverged)),
            "statistics": "over the finite values of each metric; std with ddof = 1; "
            "percentiles interpolate linearly",
            "metrics": {
                name: {"unit": METRIC_UNITS[name], **describe(self.metric(name))}
                for name in METRIC_NAMES
            },
        }

    def error_band(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position error p5, p50 and p95 over the runs at each kept row, m (NaN ignored)."""
        finite = np.isfinite(self.position_error)
        if not finite.any():
            nan = np.full(self.t.shape, np.nan)
            return nan, nan, nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows stay NaN
            p5, p50, p95 = np.nanpercentile(self.position_error, [5, 50, 95], axis=0)
        return p5, p50, p95

    def nees_band(self, probability: float = 0.95):
        """:func:`neurotrack.experiments.stats.nees_band` of the kept NEES rows."""
        return nees_band(self.nees, probability)


def run_montecarlo(
    scenario: Scenario,
    n_runs: int,
    *,
    workers: int | None = None,
    chunk: int = DEFAULT_CHUNK,
    keep_every: int | None = None,
    threads: int | None = None,
    on_progress: Callable[[int], None] | None = None,
    max_memory: float | None = None,
) -> MonteCarloResult:
    """Run ``scenario`` with seeds ``sim.seed + 0 … sim.seed + n_runs - 1``.

    Parameters
    ----------
    scenario : Scenario
    n_runs : int
    workers : int, optional
        Local worker processes (default 1: everything runs in this process, numba's
        threads spreading each batch over the cores); with one, or with a single task,
        everything runs in this process.
    chunk : int
        Robots per task.
    keep_every : int, optional
        Keep every k-th row of the position error and NEES (default: about
        :data:`KEPT_ROWS` rows, :func:`default_keep_every`).
    threads : int, optional
        Threads per task (default: all cores in this process, the cores shared
        out over a pool's processes).
    on_progress : callable, optional
        Called with the number of robots of each finished task.
    max_memory : float, optional
        Largest memory estimate (:func:`montecarlo_memory`) accepted, GB (10⁹ bytes);
        default 3/4 of this machine's memory
        (:data:`neurotrack.experiments.executor.MEMORY_FRACTION`).

    Returns
    -------
    MonteCarloResult
        The same, bit for bit, for every ``workers``, ``chunk`` and ``threads``.

    Raises
    ------
    SweepError
        ``n_runs``, ``chunk``, ``workers`` or ``keep_every`` below 1; a memory estimate
        above the limit (before anything runs).
    WorkerError
        A worker process died.
    """
    if n_runs < 1:
        raise SweepError(f"runs must be >= 1 (got {n_runs})")
    if chunk < 1:
        raise SweepError(f"chunk must be >= 1 (got {chunk})")
    keep = default_keep_every(scenario.n_steps) if keep_every is None else int(keep_every)
    if keep < 1:
        raise SweepError(f"keep_every must be >= 1 (got {keep_every})")
    check_memory(
        montecarlo_memory(
            n_runs, scenario.n_steps, keep, concurrent_robots(workers, threads, n_runs, chunk)
        ),
        f"the Monte Carlo of {n_runs:,} runs",
        "ask for fewer runs",
        max_memory,
    )
    seeds = int(scenario.sim.seed) + np.arange(n_runs, dtype=np.int64)
    tasks = pack_tasks([(0, scenario_to_toml(scenario), seeds)], chunk)
    parts: dict[int, dict] = {}
    with Runner(workers, threads=threads) as runner:
        for i, outputs in runner.run(tasks, keep):
            for piece, output in zip(tasks[i], outputs, strict=True):
                parts[piece.start] = output
                if on_progress is not None:
                    on_progress(len(piece.seeds))
    ordered = [parts[s] for s in sorted(parts)]
    t = ordered[0]["t"]
    if any(not np.array_equal(p["t"], t) for p in ordered):
        raise RuntimeError("tasks returned different kept times")
    return MonteCarloResult(
        BatchResult(
            scenario=scenario,
            seeds=np.concatenate([p["seeds"] for p in ordered]),
            metrics=np.concatenate([p["metrics"] for p in ordered]),
            diverged=np.concatenate([p["diverged"] for p in ordered]),
            t=t,
            position_error=np.concatenate([p["position_error"] for p in ordered]),
            nees=np.concatenate([p["nees"] for p in ordered]),
        )
    )


def montecarlo_runs_csv(mc: MonteCarloResult) -> str:
    """The text of a Monte Carlo's ``runs.csv``: seed, diverged, then every metric."""
    return csv_text(
        ["seed", "diverged", *METRIC_NAMES], run_rows([], mc.seeds, mc.diverged, mc.metrics)
    )
