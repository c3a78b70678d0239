"""Parameter sweeps: the grid, its validated cells, running them, resuming, the tables.

The Cartesian product of a grid ``{key: [values]}`` of scenario settings; every cell runs
the same seeds ``sim.seed + 0 … sim.seed + R - 1`` (common random numbers: the cells
differ only by their settings, not by their noise).  :func:`run_sweep` writes::

    OUT/sweep.json          manifest written first: grid, runs per cell, each cell's
                            values and scenario digest
    OUT/cells.csv           cell id -> its grid values
    OUT/cells/<id>.csv      one finished cell: cell, grid values, seed, diverged,
                            metrics, one row per run (written atomically as soon as
                            the cell is complete)
    OUT/runs.csv            every run of every cell, cells in order
    OUT/runs.parquet        the same, when pyarrow is installed
    OUT/summary.csv         per cell and metric: count, mean, std, p5, p50, p95

and :func:`neurotrack.io.experiments.write_sweep` adds ``OUT/figures/``.

Run again with the same ``OUT`` and the same scenario, grid and runs per cell, a sweep
skips every cell whose file exists; with anything else it refuses (:class:`SweepError`,
naming what differs) rather than mixing results.  Grid values are those the cells'
scenarios hold (``controller.c1=1`` is the float 1.0, written ``1.0``), so two spellings
of one setting are the same sweep.  A manifest or cell file that cannot be read back is
refused with its name, before anything runs; so is a request whose memory estimate
(:func:`sweep_memory`) exceeds the limit of
:func:`neurotrack.experiments.executor.check_memory`.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from neurotrack.atomic import write_atomic
from neurotrack.batch import loop_features
from neurotrack.experiments.errors import SweepError
from neurotrack.experiments.executor import (
    DEFAULT_CHUNK,
    Runner,
    check_memory,
    concurrent_robots,
    pack_tasks,
    robot_bytes,
)
from neurotrack.experiments.stats import SWEEP_STATS, describe
from neurotrack.experiments.tables import csv_text, float_text, run_rows, write_parquet
from neurotrack.layout import METRIC_NAMES, METRIC_UNITS
from neurotrack.scenario import (
    NONE_WORD,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_value,
    scenario_to_toml,
    split_assignment,
    value_text,
)

MAX_CELLS = 100_000
"""Largest grid a sweep accepts (a guard against a mistyped grid)."""

MANIFEST_FORMAT = 1

CELL_BYTES = 32_000
"""Memory of one cell, bytes (31 kB measured with tracemalloc): its validated scenario
(15.5 kB), the TOML text its tasks carry, its manifest entry and table rows."""

ROW_BYTES = 2_000
"""Memory of one run of a sweep once its cell is finished, bytes: its row of text in the
cell's body and in ``runs.csv``, its arrays (1.8 to 2.2 kB measured with tracemalloc)."""

CELL_ROW_BYTES = 6_000
"""Memory of one row of the cell being written or read back, bytes: the row's cells as
Python strings and its text (measured 6 kB beyond :data:`ROW_BYTES`)."""


# ---------------------------------------------------------------------------------------
# Grids


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets, braces and quotes.

    So ``[0.0,1.0,0.0],[1.0,1.0,0.0]`` is two values.
    """
    items: list[str] = []
    buf: list[str] = []
    depth, quote, escaped = 0, None, False
    for ch in text:
        if quote is not None:
            buf.append(ch)
            if escaped:
                escaped = False
            elif ch == "\\" and quote == '"':
                escaped = True
            elif ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(buf))
            buf = []
            continue
        buf.append(ch)
    items.append("".join(buf))
    return items


def _same(a: object, b: object) -> bool:
    """Equal as settings: 1 and 1.0 set the same float; true and 1 are different settings;
    lists and tables entry by entry."""
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple | dict) or isinstance(b, list | tuple | dict):
        return False
    return a == b and isinstance(a, bool) == isinstance(b, bool)


def _setting(scenario: Scenario, key: str, given: object) -> object:
    """The value a validated scenario holds at a dotted key (``name[i]`` indexing a list),
    as plain data: what the cell runs with, whatever the spelling it was given in.  An
    unset optional setting is :data:`neurotrack.scenario.NONE_WORD`, as files spell it."""
    node: object = scenario.model_dump(mode="json")
    for part in key.split("."):
        name, bracket, index = part.partition("[")
        try:
            node = node[name]  # type: ignore[index]
            if bracket:
                node = node[int(index.rstrip("]"))]  # type: ignore[index]
        except (KeyError, IndexError, TypeError, ValueError):
            # Not where the key says (validation moved it): the value as given.
            return given
    return NONE_WORD if node is None else node


def parse_grid(items: Sequence[str]) -> dict[str, tuple]:
    """Parse ``--grid KEY=V1,V2,...`` items into ``{key: (values...)}``.

    Each value is read as TOML, like ``--set`` (:func:`neurotrack.scenario.parse_set`):
    ``3``, ``0.01``, ``[1.0,2.0,0.0]``, ``"text"``, ``true``; anything else is a bare
    string. Commas inside brackets or quotes do not split. Whether a key and its values
    fit the scenario schema is checked by :func:`plan_sweep`.

    Raises
    ------
    ScenarioError
        No item; an item without ``=`` or with a key that is not a dotted
        ``section.key``; a key given twice; no value, an empty value or a value given
        twice.
    """
    if not items:
        raise ScenarioError(
            "sweep: give at least one --grid KEY=V1,V2,..., e.g. --grid controller.c1=1,3,10"
        )
    grid: dict[str, tuple] = {}
    for item in items:
        split = split_assignment(item)
        if split is None:
            raise ScenarioError(
                f"malformed --grid {item!r}: expected KEY=V1,V2,... with a dotted key, "
                "e.g. controller.c1=1,3,10 or sensors.pose_std=0.01,0.05"
            )
        key, text = split
        if key in grid:
            raise ScenarioError(
                f"--grid {key}: the key is given twice; list all its values "
                f"in one --grid {key}=V1,V2,..."
            )
        if not text.strip():
            raise ScenarioError(f"--grid {key}: no values; expected {key}=V1,V2,...")
        values: list[object] = []
        for n, raw in enumerate(split_values(text), start=1):
            if not raw.strip():
                raise ScenarioError(f"--grid {key}={text}: value {n} is empty (a stray comma?)")
            value = parse_value(raw.strip())
            if any(_same(value, v) for v in values):
                raise ScenarioError(f"--grid {key}={text}: the value {raw.strip()} is given twice")
            values.append(value)
        grid[key] = tuple(values)
    return grid


# ---------------------------------------------------------------------------------------
# Plans


@dataclass(frozen=True, eq=False)
class Cell:
    """One point of a grid: its settings, its validated scenario and its seeds."""

    index: int
    id: str
    values: dict[str, object]
    scenario: Scenario
    seeds: np.ndarray

    @property
    def texts(self) -> list[str]:
        """The grid values as written in the tables, in grid order."""
        return [value_text(v) for v in self.values.values()]


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """The validated cells of a sweep, in grid order (the last key varies fastest)."""

    grid: dict[str, tuple]
    runs_per_cell: int
    cells: tuple[Cell, ...]

    @property
    def keys(self) -> list[str]:
        return list(self.grid)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.grid.values())

    @property
    def header(self) -> list[str]:
        """Columns of a cell file and of ``runs.csv``."""
        return ["cell", *self.keys, "seed", "diverged", *METRIC_NAMES]

    def manifest(self) -> dict:
        """The content of ``sweep.json``: everything the results depend on, and the first
        cell's scenario (``scenario``, to name the setting that differs when another
        sweep meets this directory; the cells' digests already cover it)."""
        return {
            "neurotrack_sweep": MANIFEST_FORMAT,
            "grid": {k: list(v) for k, v in self.grid.items()},
            "runs_per_cell": self.runs_per_cell,
            "seeds": "each cell: its sim.seed + 0 ... + runs_per_cell - 1 (the same "
            "seeds in every cell unless the grid sets sim.seed)",
            "cells": [
                {
                    "id": c.id,
                    "values": dict(c.values),
                    "first_seed": int(c.seeds[0]),
                    "scenario_sha256": hashlib.sha256(
                        scenario_to_toml(c.scenario).encode("utf-8")
                    ).hexdigest(),
                }
                for c in self.cells
            ],
            "scenario": self.cells[0].scenario.model_dump(mode="json"),
        }

    def memory(
        self,
        workers: int | None = None,
        threads: int | None = None,
        chunk: int = DEFAULT_CHUNK,
        cluster: bool = False,
    ) -> int:
        """:func:`sweep_memory` of this plan run with these workers, threads and chunk, in
        bytes; on a cluster, whose workers simulate the robots, its results only."""
        n_runs = len(self.cells) * self.runs_per_cell
        return sweep_memory(
            len(self.cells),
            self.runs_per_cell,
            _value_chars(self.grid),
            max(c.scenario.n_steps for c in self.cells),
            0 if cluster else concurrent_robots(workers, threads, n_runs, chunk),
        )


def check_metric(metric: str) -> None:
    """``SweepError`` naming the metrics unless ``metric`` is one of them (the sweep's figure
    and printed table show one metric)."""
    if metric not in METRIC_NAMES:
        raise SweepError(f"--metric {metric}: unknown metric; metrics: {', '.join(METRIC_NAMES)}")


def cell_id(index: int, n_cells: int) -> str:
    """``cell-000``, ``cell-001``, …: at least three digits, as many as the grid needs."""
    return f"cell-{index:0{max(3, len(str(n_cells - 1)))}d}"


def sweep_memory(
    n_cells: int,
    runs_per_cell: int,
    value_chars: int = 0,
    n_steps: int = 0,
    robots_at_once: int = 0,
) -> int:
    """Estimated peak memory of a sweep, bytes, beyond the program's own.

    :data:`CELL_BYTES` per cell; per run its seed in the plan, :data:`ROW_BYTES` and its
    grid values' text (held three times: cell body, ``runs.csv``, its encoding); the
    rows of one cell being written or read (:data:`CELL_ROW_BYTES` each); and at most a
    full log for every robot simulated at once
    (:func:`neurotrack.experiments.executor.robot_bytes`).  Measured peak resident
    memory of 4 cells × 5·10⁴ runs, less that of a 10-run Monte Carlo, was 0.76 of this.

    Parameters
    ----------
    n_cells, runs_per_cell : int
    value_chars : int
        Characters of a row's grid values (the longest value of each key).
    n_steps : int
        Steps of the longest cell's runs.
    robots_at_once : int
        Robots simulated at the same time on this machine
        (:func:`neurotrack.experiments.executor.concurrent_robots`; 0 on a cluster).
    """
    n_runs = int(n_cells) * int(runs_per_cell)
    return (
        int(n_cells) * CELL_BYTES
        + n_runs * (8 + ROW_BYTES + 3 * int(value_chars))
        + int(runs_per_cell) * CELL_ROW_BYTES
        + int(robots_at_once) * robot_bytes(n_steps)
    )


def _value_chars(grid: Mapping[str, Sequence]) -> int:
    return sum(max(len(value_text(v)) + 1 for v in values) for values in grid.values())


def _sweep_size(n_cells: int, runs_per_cell: int) -> str:
    return f"the sweep of {n_cells:,} cells × {runs_per_cell:,} runs per cell"


def plan_sweep(
    scenario: str | os.PathLike,
    grid: Mapping[str, Sequence],
    runs_per_cell: int,
    overrides: Mapping[str, object] | None = None,
    max_memory: float | None = None,
) -> SweepPlan:
    """Validate every cell of a grid.

    Parameters
    ----------
    scenario : str or path
        A preset name or a scenario file, as for :func:`neurotrack.load_scenario`.
    grid : mapping
        Dotted key -> values (:func:`parse_grid`); cells are the Cartesian product,
        the last key varying fastest.
    runs_per_cell : int
        Seeds per cell: the cell's ``sim.seed + 0 … + runs_per_cell - 1``.
    overrides : mapping, optional
        Settings applied to every cell (``--set``); a key may not be in both.
    max_memory : float, optional
        Largest memory estimate of the sweep's cells and results accepted, GB (10⁹ bytes);
        default 3/4 of this machine's memory
        (:data:`neurotrack.experiments.executor.MEMORY_FRACTION`).  :func:`run_sweep`
        checks it again with the robots simulated at once.

    Returns
    -------
    SweepPlan
        Its grid and cells hold the values the cells' scenarios hold (``1`` given for a
        float setting is 1.0).

    Raises
    ------
    ScenarioError
        An empty grid or value list, a key also in ``overrides``, too many cells, or a
        cell that is not a valid scenario (the message names the cell's settings and
        the schema's allowed keys or values), or two values of a key that set the same.
    SweepError
        A memory estimate above the limit (before any cell is made).
    """
    axes = {str(k): tuple(v) for k, v in grid.items()}
    if not axes:
        raise ScenarioError("sweep: the grid is empty; give at least one --grid KEY=V1,V2,...")
    for key, options in axes.items():
        if not options:
            raise ScenarioError(f"--grid {key}: no values")
    overrides = dict(overrides or {})
    both = [k for k in axes if k in overrides]
    if both:
        raise ScenarioError(f"{', '.join(both)}: set by both --set and --grid; give it once")
    if runs_per_cell < 1:
        raise ScenarioError(f"runs per cell must be >= 1 (got {runs_per_cell})")
    n_cells = math.prod(len(v) for v in axes.values())
    if n_cells > MAX_CELLS:
        raise ScenarioError(f"the grid has {n_cells:,} cells; at most {MAX_CELLS:,} allowed")
    # Before the cells' seeds exist: they alone are 8 bytes per run.
    check_memory(
        sweep_memory(n_cells, runs_per_cell, _value_chars(axes)),
        _sweep_size(n_cells, runs_per_cell),
        "ask for fewer cells or runs per cell",
        max_memory,
    )
    cells = []
    normal: dict[str, list] = {k: [None] * len(v) for k, v in axes.items()}
    positions = itertools.product(*(range(len(v)) for v in axes.values()))
    for index, position in enumerate(positions):
        given = {k: axes[k][j] for k, j in zip(axes, position, strict=True)}
        try:
            cell_scenario = load_scenario(scenario, {**overrides, **given})
        except ScenarioError as exc:
            settings = ", ".join(f"{k}={value_text(v)}" for k, v in given.items())
            raise ScenarioError(f"grid cell {settings}: {exc}") from None
        values = {k: _setting(cell_scenario, k, v) for k, v in given.items()}
        for key, j in zip(axes, position, strict=True):
            if normal[key][j] is None:
                normal[key][j] = values[key]
        seeds = int(cell_scenario.sim.seed) + np.arange(runs_per_cell, dtype=np.int64)
        cells.append(Cell(index, cell_id(index, n_cells), values, cell_scenario, seeds))
    for key, held in normal.items():
        for j, value in enumerate(held):
            twin = next((i for i in range(j) if _same(held[i], value)), None)
            if twin is not None:
                raise ScenarioError(
                    f"--grid {key}: {value_text(axes[key][twin])} and "
                    f"{value_text(axes[key][j])} are the same setting "
                    f"({value_text(value)}); give it once"
                )
    return SweepPlan({k: tuple(v) for k, v in normal.items()}, int(runs_per_cell), tuple(cells))


# ---------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Every run of a sweep, read back from its cell files.

    Attributes
    ----------
    plan : SweepPlan
    seeds : ndarray of int64, shape (n_cells, R)
    metrics : ndarray, shape (n_cells, R, len(METRIC_NAMES))
    diverged : ndarray of bool, shape (n_cells, R)
    """

    plan: SweepPlan
    seeds: np.ndarray
    metrics: np.ndarray
    diverged: np.ndarray

    @property
    def scenario(self) -> Scenario:
        """The first cell's scenario (for its name)."""
        return self.plan.cells[0].scenario

    @property
    def grid(self) -> dict[str, tuple]:
        return self.plan.grid

    def metric(self, name: str) -> np.ndarray:
        """One metric, shape (n_cells, R)."""
        try:
            return self.metrics[:, :, METRIC_NAMES.index(name)]
        except ValueError:
            raise KeyError(f"no metric {name!r}; metrics: {', '.join(METRIC_NAMES)}") from None

    def cell_statistic(self, name: str, stat: str) -> np.ndarray:
        """A statistic (:func:`describe`) of a metric per cell, shaped as the grid."""
        values = [describe(row, [stat])[stat] for row in self.metric(name)]
        return np.asarray(values, dtype=float).reshape(self.plan.shape)

    def summary_rows(self) -> list[list[str]]:
        """The rows of ``summary.csv``: per cell and metric, count and :data:`SWEEP_STATS`."""
        rows = []
        for cell in self.plan.cells:
            for j, name in enumerate(METRIC_NAMES):
                stats = describe(self.metrics[cell.index, :, j], SWEEP_STATS)
                rows.append(
                    [
                        cell.id,
                        *cell.texts,
                        name,
                        METRIC_UNITS[name],
                        str(stats["count"]),
                        *(float_text(stats[s]) for s in SWEEP_STATS),
                    ]
                )
        return rows


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did."""

    result: SweepResult
    skipped: int  # cells found finished in OUT/cells
    computed: int  # cells run now
    # Drawn by neurotrack.io.experiments.write_sweep; run_sweep draws none.
    figures: list[Path] = field(default_factory=list)
    where: str = ""  # where the cells ran: "in this process", "on 2 worker processes", ...


# ---------------------------------------------------------------------------------------
# Running and resuming


def _shown(values: object) -> str:
    if isinstance(values, list):
        return ", ".join(value_text(v) for v in values) or "none"
    return value_text(values)


def _flat(data: Mapping, prefix: str = "") -> dict[str, object]:
    """Nested tables as ``{dotted key: value}``; lists are values."""
    flat: dict[str, object] = {}
    for key, value in data.items():
        if isinstance(value, Mapping):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _differences(old: dict, new: dict) -> list[str]:
    """What differs between two manifests of this format, as the refusal says it."""
    found = []
    if list(old["grid"]) != list(new["grid"]):
        found.append(
            f"the grid's keys: {', '.join(old['grid'])} in it, {', '.join(new['grid'])} asked"
        )
    else:
        found += [
            f"--grid {key}: {_shown(old['grid'][key])} in it, {_shown(values)} asked"
            for key, values in new["grid"].items()
            if not _same(old["grid"][key], values)
        ]
    if old["runs_per_cell"] != new["runs_per_cell"]:
        found.append(f"--runs-per-cell: {old['runs_per_cell']} in it, {new['runs_per_cell']} asked")
    if found or len(old["cells"]) != len(new["cells"]):
        return found
    seed = next(
        (
            (was["first_seed"], cell["first_seed"])
            for was, cell in zip(old["cells"], new["cells"], strict=True)
            if was["first_seed"] != cell["first_seed"]
        ),
        None,
    )
    if seed is not None:
        found.append(f"the first seed (sim.seed): {seed[0]} in it, {seed[1]} asked")
    if all(
        was["scenario_sha256"] == cell["scenario_sha256"]
        for was, cell in zip(old["cells"], new["cells"], strict=True)
    ):
        return found
    # Same grid: the settings the cells share differ.
    if isinstance(old.get("scenario"), dict):
        before, after = _flat(old["scenario"]), _flat(new["scenario"])
        keys = [
            k
            for k in dict.fromkeys([*before, *after])
            if k != "sim.seed" and not _same(before.get(k), after.get(k))
        ]
        shown = [
            f"{k}: {_shown(before.get(k, 'unset'))} in it, {_shown(after.get(k, 'unset'))} asked"
            for k in keys[:3]
        ]
        if shown:
            more = f" (and {len(keys) - 3} more)" if len(keys) > 3 else ""
            return [*found, f"the scenario's {'; '.join(shown)}{more}"]
        return found
    return found or ["the scenario the cells share (another scenario file or preset, or --set)"]


def _manifest_problem(old: object) -> str | None:
    """What makes a parsed ``sweep.json`` not a manifest of this format, or None."""
    if not isinstance(old, dict):
        return f"a JSON {type(old).__name__}, not an object"
    if old.get("neurotrack_sweep") != MANIFEST_FORMAT:
        return f"not a sweep manifest of format {MANIFEST_FORMAT}"
    grid, runs, cells = old.get("grid"), old.get("runs_per_cell"), old.get("cells")
    if not (isinstance(grid, dict) and all(isinstance(v, list) for v in grid.values())):
        return "its grid is not a table of value lists"
    if not isinstance(runs, int) or isinstance(runs, bool):
        return "its runs_per_cell is not an integer"
    fields = {"id": str, "values": dict, "first_seed": int, "scenario_sha256": str}
    if not (
        isinstance(cells, list)
        and all(
            isinstance(c, dict) and all(isinstance(c.get(k), t) for k, t in fields.items())
            for c in cells
        )
    ):
        return "its cells are not a list of {id, values, first_seed, scenario_sha256}"
    return None


def _check_manifest(out: Path, manifest: dict) -> None:
    path = out / "sweep.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
            problem = _manifest_problem(old)
        except UnicodeDecodeError:
            problem = "not UTF-8 text"
        except ValueError as exc:
            problem = f"not JSON: {exc}"
        except OSError as exc:
            problem = f"cannot be read: {exc.strerror or exc}"
        if problem is not None:
            raise SweepError(
                f"{path} is damaged ({problem}); without it the finished cells cannot be "
                f"checked: remove the directory {out} to start over, or use another --out"
            )
        new = json.loads(json.dumps(manifest))
        shared = [k for k in new if k != "scenario"]  # "scenario" only words the message
        if set(old) - {"scenario"} != set(shared) or not all(_same(old[k], new[k]) for k in shared):
            what = _differences(old, new)
            raise SweepError(
                f"{out} holds a different sweep ({'; '.join(what) or 'another format'}); its "
                "finished cells would not match. Use another --out, or remove the directory "
                "to start over"
            )
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SweepError(
            f"{out} exists and is not a sweep directory (no sweep.json); choose another --out"
        )


def _read_cell(path: Path, plan: SweepPlan, cell: Cell) -> tuple[str, tuple]:
    """A finished cell file's body (its rows as text) and its parsed arrays.

    Raises
    ------
    SweepError
        The file cannot be read, is not UTF-8 or not CSV, or its columns, rows, cell,
        grid values, seeds, ``diverged`` flags or metrics are not what the plan makes; the
        message names the file and says to remove it (the cell is then run again).
    """
    try:
        body, arrays = _parse_cell(path.read_text(encoding="utf-8"), plan, cell)
    except UnicodeDecodeError:
        problem = "it is not UTF-8 text"
    except OSError as exc:
        problem = f"it cannot be read ({exc.strerror or exc})"
    except csv.Error as exc:
        problem = f"it is not CSV ({exc})"
    except _CellProblem as exc:
        problem = str(exc)
    else:
        return body, arrays
    raise SweepError(f"{path}: {problem}; remove the file to recompute the cell")


class _CellProblem(Exception):
    """What is wrong with a cell file's text."""


def _parse_cell(text: str, plan: SweepPlan, cell: Cell) -> tuple[str, tuple]:
    header_line, _, body = text.partition("\n")
    if next(csv.reader([header_line]), None) != plan.header:
        raise _CellProblem("its columns differ from this version's")
    rows = list(csv.reader(io.StringIO(body)))
    if len(rows) != plan.runs_per_cell:
        raise _CellProblem(f"it has {len(rows)} rows, not {plan.runs_per_cell}")
    n_keys = len(plan.keys)
    width = len(plan.header)
    values = list(cell.values.values())
    spelled = True  # every row spells the grid values as this version does
    for line, row in enumerate(rows, start=2):
        if len(row) != width:
            raise _CellProblem(f"line {line} has {len(row)} columns, not {width}")
        if row[0] != cell.id:
            raise _CellProblem(f"line {line} is of {row[0]!r}, not {cell.id}")
        if row[1 : n_keys + 1] != cell.texts:
            if not all(
                _same(parse_value(t), v) for t, v in zip(row[1 : n_keys + 1], values, strict=True)
            ):
                raise _CellProblem(f"line {line}'s grid values differ from the plan's")
            spelled = False
        if row[n_keys + 2] not in ("True", "False"):
            raise _CellProblem(f"line {line}'s diverged is {row[n_keys + 2]!r}, not True or False")
    try:
        seeds = np.array([int(r[n_keys + 1]) for r in rows], dtype=np.int64)
    except (ValueError, OverflowError):
        raise _CellProblem("a seed is not an integer") from None
    if not np.array_equal(seeds, cell.seeds):
        raise _CellProblem("its seeds differ from the plan's")
    diverged = np.array([r[n_keys + 2] == "True" for r in rows])
    try:
        metrics = np.array(
            [[float(x) if x else math.nan for x in r[n_keys + 3 :]] for r in rows], dtype=float
        ).reshape(len(rows), len(METRIC_NAMES))
    except ValueError:
        raise _CellProblem("a metric is not a number") from None
    if not spelled:
        # Written by a version that kept the grid's spelling (1 for 1.0): the same values,
        # in this version's text, so that runs.csv agrees with cells.csv and summary.csv.
        body = csv_text(plan.header, run_rows([cell.id, *cell.texts], seeds, diverged, metrics))
        body = body.partition("\n")[2]
    return body, (seeds, diverged, metrics)


def run_sweep(
    plan: SweepPlan,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    chunk: int = DEFAULT_CHUNK,
    cluster: str | None = None,
    connect_timeout: float = 10.0,
    threads: int | None = None,
    on_start: Callable[[int, int, str], None] | None = None,
    on_progress: Callable[[int], None] | None = None,
    on_cell: Callable[[Cell], None] | None = None,
    max_memory: float | None = None,
) -> SweepOutcome:
    """Run the cells of a plan that are not finished in ``out_dir``, then write the tables.

    Parameters
    ----------
    plan : SweepPlan
    out_dir : path
        New, empty, or a directory of the same sweep (same :meth:`SweepPlan.manifest`),
        whose finished cells are kept and not run again.
    workers : int, optional
        Local worker processes (default 1: this process, threads spreading
        each batch over the cores).
    chunk : int
        Largest number of robots per task.
    cluster : str, optional
        Address of a Dask scheduler, e.g. ``tcp://10.0.0.5:8786``; the tasks run there.
    connect_timeout : float
        Seconds to wait for the scheduler.
    threads : int, optional
        Threads per task.
    on_start : callable, optional
        Called once with (cells to run, cells already finished, where they run).
    on_progress : callable, optional
        Called with the number of robots of each finished piece of a cell.
    on_cell : callable, optional
        Called with each cell once its file is written.
    max_memory : float, optional
        Largest memory estimate (:meth:`SweepPlan.memory`) accepted, GB (10⁹ bytes);
        default 3/4 of this machine's memory
        (:data:`neurotrack.experiments.executor.MEMORY_FRACTION`).

    Returns
    -------
    SweepOutcome
        With no figures (:func:`neurotrack.io.experiments.write_sweep` draws them).

    Raises
    ------
    SweepError
        ``out_dir`` holds another sweep or something else, its manifest or a finished
        cell file is damaged or does not match the plan, a bad ``chunk`` or ``--cluster``
        address, Dask is missing, or the memory estimate is above the limit; all before
        anything runs or is written.
    WorkerError
        The cluster cannot be reached, or a worker or task failed.
    """
    if chunk < 1:
        raise SweepError(f"chunk must be >= 1 (got {chunk})")
    check_memory(
        plan.memory(workers, threads, chunk, cluster=cluster is not None),
        _sweep_size(len(plan.cells), plan.runs_per_cell),
        "ask for fewer cells or runs per cell",
        max_memory,
    )
    out = Path(out_dir)
    manifest = plan.manifest()
    _check_manifest(out, manifest)
    cells_dir = out / "cells"
    # A damaged cell file is found now, not after the other cells have run.
    for cell in plan.cells:
        if (cells_dir / f"{cell.id}.csv").is_file():
            _read_cell(cells_dir / f"{cell.id}.csv", plan, cell)
    with Runner(workers, cluster, connect_timeout, threads) as runner:
        # Connected (or not needed): only now is anything written.
        cells_dir.mkdir(parents=True, exist_ok=True)
        if not (out / "sweep.json").is_file():
            write_atomic(out / "sweep.json", json.dumps(manifest, indent=2) + "\n")
        if not (out / "cells.csv").is_file():
            write_atomic(
                out / "cells.csv",
                csv_text(["cell", *plan.keys], [[c.id, *c.texts] for c in plan.cells]),
            )
        # Left by a process killed without a chance to clean up (SIGKILL, power loss).
        for stale in cells_dir.glob(".*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
        todo = [c for c in plan.cells if not (cells_dir / f"{c.id}.csv").is_file()]
        skipped = len(plan.cells) - len(todo)
        tasks = pack_tasks([(c.index, scenario_to_toml(c.scenario), c.seeds) for c in todo], chunk)
        where = runner.describe(len(tasks)) if tasks else "nothing to run"
        if on_start is not None:
            on_start(len(todo), skipped, where)
        pending: dict[int, dict[int, dict]] = {c.index: {} for c in todo}
        # One compiled loop for the whole grid, whatever features its cells turn on.
        features = loop_features(c.scenario for c in todo)
        for i, outputs in runner.run(tasks, None, features):
            for piece, output in zip(tasks[i], outputs, strict=True):
                parts = pending[piece.owner]
                parts[piece.start] = output
                if on_progress is not None:
                    on_progress(len(piece.seeds))
                cell = plan.cells[piece.owner]
                if sum(len(p["seeds"]) for p in parts.values()) < len(cell.seeds):
                    continue
                ordered = [parts[s] for s in sorted(parts)]
                rows = run_rows(
                    [cell.id, *cell.texts],
                    np.concatenate([p["seeds"] for p in ordered]),
                    np.concatenate([p["diverged"] for p in ordered]),
                    np.concatenate([p["metrics"] for p in ordered]),
                )
                write_atomic(cells_dir / f"{cell.id}.csv", csv_text(plan.header, rows))
                del pending[piece.owner]
                if on_cell is not None:
                    on_cell(cell)
    result = _write_tables(plan, out)
    return SweepOutcome(result, skipped, len(todo), [], where)


def _write_tables(plan: SweepPlan, out: Path) -> SweepResult:
    """Read every cell file back; write runs.csv, runs.parquet and summary.csv."""
    bodies, seeds, diverged, metrics = [], [], [], []
    for cell in plan.cells:
        body, (s, d, m) = _read_cell(out / "cells" / f"{cell.id}.csv", plan, cell)
        bodies.append(body)
        seeds.append(s)
        diverged.append(d)
        metrics.append(m)
    result = SweepResult(
        plan=plan, seeds=np.stack(seeds), metrics=np.stack(metrics), diverged=np.stack(diverged)
    )
    header = csv_text(plan.header, [])
    # The cell files' own rows, concatenated: runs.csv is the same bytes whether the
    # cells were run now or by an earlier, interrupted sweep.
    write_atomic(out / "runs.csv", header + "".join(bodies))
    r = result.seeds.shape[1]
    columns: dict[str, Sequence | np.ndarray] = {
        "cell": [c.id for c in plan.cells for _ in range(r)]
    }
    for key in plan.keys:
        columns[key] = [c.values[key] for c in plan.cells for _ in range(r)]
    columns["seed"] = result.seeds.reshape(-1)
    columns["diverged"] = result.diverged.reshape(-1)
    for j, name in enumerate(METRIC_NAMES):
        columns[name] = result.metrics[:, :, j].reshape(-1)
    parquet = out / "runs.parquet"
    if not write_parquet(parquet, columns) and parquet.exists():
        parquet.unlink()  # from a run that had pyarrow: it would be stale now
    write_atomic(
        out / "summary.csv",
        csv_text(
            ["cell", *plan.keys, "metric", "unit", "count", *SWEEP_STATS], result.summary_rows()
        ),
    )
    return result
