"""Parameter sweeps: grid parsing, tables equal to the batch kernel's output, identical
results for any number of workers and on a Dask cluster, and resuming a killed sweep."""

from __future__ import annotations

import csv
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.experiments import (
    SWEEP_STATS,
    SweepError,
    describe,
    parse_grid,
    plan_sweep,
    split_values,
)
from neurotrack.io.experiments import write_sweep as run_sweep
from neurotrack.layout import METRIC_NAMES as METRICS
from neurotrack.outputs import OutputError
from neurotrack.scenario import ScenarioError

# Six cells whose settings change the results; 64 runs of 5000 steps per cell make a cell
# take a few tenths of a second, long enough to stop a sweep between two cells.
GRID = ["--grid", "controller.c2=5,20,60", "--grid", "sensors.pose_std=0.01,0.05"]
SETS = ["--set", "sim.duration=5.0", "--set", "sim.dt=0.001"]
RUNS = 64


def neurotrack(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "neurotrack.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def sweep_args(out: Path, *extra: str) -> list[str]:
    return [
        "sweep",
        "report",
        *GRID,
        *SETS,
        "--runs-per-cell",
        str(RUNS),
        "--out",
        str(out),
        "--no-plots",
        *extra,
    ]


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def metric_array(rows: list[dict[str, str]]) -> np.ndarray:
    return np.array([[float(r[m]) if r[m] else np.nan for m in METRICS] for r in rows])


def hidden_files(root: Path) -> list[Path]:
    return [p for p in root.rglob(".*")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted sweep of GRID in this process (--workers 1)."""
    out = tmp_path_factory.mktemp("reference") / "sweep"
    res = neurotrack(*sweep_args(out, "--workers", "1"), cwd=out.parent)
    assert res.returncode == 0, res.stderr
    assert "6 cells run, 0 already done (in this process)" in res.stderr
    return out


# ---------------------------------------------------------------- grid parsing


def test_split_values_keeps_lists_and_strings_whole():
    assert split_values("1,3,10") == ["1", "3", "10"]
    assert split_values("[0.0,1.0,0.0],[1.0, 2.0, 0.0]") == ["[0.0,1.0,0.0]", "[1.0, 2.0, 0.0]"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]
    grid = parse_grid(
        [
            "initial.pose=[0.0,0.0,0.0],[0.5,0.0,0.1]",
            "controller.kind=conventional",
            "sensors.pose_std=0.01,0.05",
            "estimator.kind=ukf,'ekf'",
        ]
    )
    assert grid == {
        "initial.pose": ([0.0, 0.0, 0.0], [0.5, 0.0, 0.1]),
        "controller.kind": ("conventional",),
        "sensors.pose_std": (0.01, 0.05),
        "estimator.kind": ("ukf", "ekf"),
    }


@pytest.mark.parametrize(
    "items",
    [
        [],
        ["controller.c1"],
        ["c1=1,2"],
        ["controller.c1="],
        ["controller.c1=1,,3"],
        ["controller.c1=1,"],
        ["controller.c1=1,3", "controller.c1=10"],
        ["controller.c1=1,1.0"],
    ],
)
def test_parse_grid_rejects(items):
    with pytest.raises(ScenarioError):
        parse_grid(items)


# Each case: the sweep arguments after the scenario, and what the message must contain.
GRID_ERRORS = {
    "no grid": ([], ["--grid", "at least one"]),
    "no equals sign": (["--grid", "controller.c1"], ["controller.c1", "KEY=V1,V2"]),
    "key without a section": (["--grid", "c1=1,2"], ["c1=1,2", "dotted key"]),
    "no values": (["--grid", "controller.c1="], ["controller.c1", "no values"]),
    "empty value": (["--grid", "controller.c1=1,,3"], ["controller.c1", "value 2", "empty"]),
    "key twice": (
        ["--grid", "controller.c1=1,3", "--grid", "controller.c1=10"],
        ["controller.c1", "twice"],
    ),
    "value twice": (["--grid", "controller.c1=1,3,1"], ["controller.c1", "1", "twice"]),
    "unknown key": (
        ["--grid", "controller.c9=1,2"],
        ["controller.c9", "unknown key", "c1", "c2", "a1", "b1", "d1"],
    ),
    "unknown section": (
        ["--grid", "contoller.c1=1,2"],
        ["contoller", "unknown key", "controller", "sensors"],
    ),
    "wrong type": (
        ["--grid", "robot.mass=10,heavy"],
        ["robot.mass=heavy", "robot.mass", "expected a number"],
    ),
    "non-positive value": (["--grid", "robot.mass=10,0"], ["robot.mass", "in [1e-06, 1e+06]"]),
    "unknown kind": (
        ["--grid", "controller.kind=bioinspired,fuzzy"],
        ["controller.kind", "fuzzy", "bioinspired", "conventional"],
    ),
    "also in --set": (
        ["--grid", "controller.c1=1,3", "--set", "controller.c1=2"],
        ["controller.c1", "--set", "--grid"],
    ),
    "bad metric": (
        ["--grid", "controller.c1=1,3", "--metric", "rmse"],
        ["--metric", "rmse", "position_rmse", "velocity_jump"],
    ),
}


@pytest.mark.parametrize("case", list(GRID_ERRORS))
def test_cli_grid_errors(case, tmp_path):
    args, pieces = GRID_ERRORS[case]
    out = tmp_path / "sweep"
    res = neurotrack("sweep", "report", *args, "--out", str(out), cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stderr.startswith("error: ")
    assert "Traceback" not in res.stderr + res.stdout
    for piece in pieces:
        assert piece in res.stderr, (piece, res.stderr)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the tables


def test_sweep_table_is_the_batch_kernels_output(tmp_path):
    grid = {"controller.c2": (5, 20), "sensors.pose_std": (0.01, 0.05)}
    plan = plan_sweep("report", grid, 8, {"sim.duration": 2.0, "sim.seed": 3})
    outcome = run_sweep(plan, tmp_path / "s", workers=1, metric="pose_estimate_rmse")
    assert (outcome.computed, outcome.skipped) == (4, 0)
    rows = read_csv(tmp_path / "s" / "runs.csv")
    assert [r["cell"] for r in rows] == [f"cell-00{i}" for i in range(4) for _ in range(8)]
    runs = metric_array(rows)
    means = []
    for cell in plan.cells:
        mine = [r for r in rows if r["cell"] == cell.id]
        assert all(r["controller.c2"] == str(cell.values["controller.c2"]) for r in mine)
        assert all(float(r["sensors.pose_std"]) == cell.values["sensors.pose_std"] for r in mine)
        # The same seeds in every cell: sim.seed + 0 ... + 7.
        assert [int(r["seed"]) for r in mine] == list(range(3, 11))
        batch = simulate_batch(cell.scenario, n_runs=8)
        np.testing.assert_array_equal(metric_array(mine), batch.metrics)
        assert [r["diverged"] == "True" for r in mine] == list(batch.diverged)
        means.append(np.mean(batch.metrics[:, METRICS.index("position_rmse")]))
    # The grid's settings reach the cells: c2 and the pose noise change the results.
    assert len(set(means)) == 4
    # A spot check against a single run with that seed.
    cell = plan.cells[3]
    single = simulate(
        load_scenario("report", {"sim.duration": 2.0, **cell.values, "sim.seed": 8})
    ).metrics()
    row = next(r for r in rows if r["cell"] == cell.id and r["seed"] == "8")
    for name in METRICS:
        expected = np.nan if single[name] is None else single[name]
        np.testing.assert_array_equal(float(row[name]) if row[name] else np.nan, expected)

    # summary.csv: per cell and metric, the statistics of the runs' finite values.
    summary = read_csv(tmp_path / "s" / "summary.csv")
    assert len(summary) == 4 * len(METRICS)
    for line in summary:
        values = runs[[r["cell"] == line["cell"] for r in rows], METRICS.index(line["metric"])]
        finite = values[np.isfinite(values)]
        assert int(line["count"]) == finite.size
        if finite.size == 0:
            assert all(line[stat] == "" for stat in SWEEP_STATS)
            continue
        expected = {
            "mean": np.mean(finite),
            "std": np.std(finite, ddof=1),
            **{f"p{q}": np.percentile(finite, q) for q in (5, 50, 95)},
        }
        for stat in SWEEP_STATS:
            got = float(line[stat]) if line[stat] else np.nan
            np.testing.assert_allclose(got, expected[stat], rtol=1e-12, atol=0)

    cells = read_csv(tmp_path / "s" / "cells.csv")
    # The values the cells run with: controller.c2 is a float, given as 5 and 20.
    assert [(c["cell"], c["controller.c2"], c["sensors.pose_std"]) for c in cells] == [
        ("cell-000", "5.0", "0.01"),
        ("cell-001", "5.0", "0.05"),
        ("cell-002", "20.0", "0.01"),
        ("cell-003", "20.0", "0.05"),
    ]
    assert [p.name for p in outcome.figures] == ["sweep_pose_estimate_rmse.png"]
    assert (tmp_path / "s" / "figures" / "sweep_pose_estimate_rmse.png").stat().st_size > 0
    # The heat map's numbers are the cell means, laid out as the grid.
    np.testing.assert_array_equal(
        outcome.result.cell_statistic("position_rmse", "mean"), np.array(means).reshape(2, 2)
    )


def test_one_key_grid_draws_a_line_plot_and_three_keys_none(tmp_path):
    plan = plan_sweep("report", {"controller.c2": (5, 60)}, 3, {"sim.duration": 1.0})
    outcome = run_sweep(plan, tmp_path / "one", workers=1)
    assert [p.name for p in outcome.figures] == ["sweep_position_rmse.png"]
    plan = plan_sweep(
        "report",
        {"controller.c2": (5,), "controller.c3": (1, 2), "sensors.pose_std": (0.01,)},
        2,
        {"sim.duration": 1.0},
    )
    outcome = run_sweep(plan, tmp_path / "three", workers=1)
    assert outcome.figures == [] and (tmp_path / "three" / "runs.csv").is_file()


def test_other_sweep_in_the_directory_is_refused(reference, tmp_path):
    before = {p: p.stat().st_mtime_ns for p in reference.rglob("*")}
    for extra in (
        ["--runs-per-cell", "8"],
        ["--grid", "controller.c3=1,2"],
        ["--set", "robot.mass=12.0"],
    ):
        args = sweep_args(reference)
        if extra[0] == "--runs-per-cell":
            args[args.index("--runs-per-cell") + 1] = extra[1]
        else:
            args += extra
        res = neurotrack(*args, cwd=tmp_path)
        assert res.returncode == 2, res.stderr
        assert "holds a different sweep" in res.stderr and "Traceback" not in res.stderr
    assert {p: p.stat().st_mtime_ns for p in reference.rglob("*")} == before
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"is not a sweep .* \(notes.txt\)"):
        run_sweep(plan_sweep("report", {"controller.c2": (5,)}, 2), tmp_path / "other")


# ---------------------------------------------------------------- workers and cluster


def test_one_and_two_workers_write_identical_files(reference, tmp_path):
    out = tmp_path / "k2"
    # --chunk 24: tasks hold parts of one cell or the end of one and the start of the next.
    res = neurotrack(*sweep_args(out, "--workers", "2", "--chunk", "24"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "6 cells run, 0 already done (on 2 worker processes)" in res.stderr
    for name in ("runs.csv", "summary.csv", "cells.csv", "sweep.json"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert sorted(p.name for p in (out / "cells").iterdir()) == [
        f"cell-00{i}.csv" for i in range(6)
    ]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dask_cluster_gives_the_same_table(reference, tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        out = tmp_path / "dask"
        res = neurotrack(
            *sweep_args(out, "--cluster", cluster.scheduler_address, "--chunk", "40"), cwd=tmp_path
        )
        # The tasks went through this cluster's scheduler.
        assert "neurotrack" in cluster.scheduler.task_prefixes
    assert res.returncode == 0, res.stderr
    assert f"on the Dask cluster at {cluster.scheduler_address}" in res.stderr
    assert (out / "runs.csv").read_bytes() == (reference / "runs.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()


def test_unreachable_cluster_is_exit_1_and_writes_nothing(tmp_path):
    out = tmp_path / "s"
    res = neurotrack(
        *sweep_args(out, "--cluster", f"tcp://127.0.0.1:{_free_port()}", "--connect-timeout", "1"),
        cwd=tmp_path,
    )
    assert res.returncode == 1, res.stderr
    assert "cannot reach the Dask scheduler" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_missing_dask_is_exit_2_with_the_extra_to_install(tmp_path):
    # Importing dask fails as it would where it is not installed.
    code = (
        "import sys; sys.modules['dask'] = sys.modules['distributed'] = None; "
        "sys.modules['dask.distributed'] = None; "
        "from neurotrack.cli import main; sys.argv = ['neurotrack'] + sys.argv[1:]; main()"
    )
    out = tmp_path / "s"
    res = subprocess.run(
        [sys.executable, "-c", code, *sweep_args(out, "--cluster", "tcp://127.0.0.1:1")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    assert "neurotrack[cluster]" in res.stderr and "Traceback" not in res.stderr
    assert not out.exists()


# ---------------------------------------------------------------- resume


def test_killed_sweep_resumes_without_recomputing(reference, tmp_path):
    import psutil

    out = tmp_path / "resumed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "neurotrack.cli",
            *sweep_args(out, "--workers", "2", "--chunk", "32"),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    cells = out / "cells"
    deadline = time.monotonic() + 240
    while not (cells.is_dir() and any(cells.glob("*.csv"))):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no cell finished in time"
        time.sleep(0.005)
    workers = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "interrupted" in stderr and "run the same command again" in stderr
    assert "Traceback" not in stderr
    # The pool's worker processes were stopped with the sweep.
    assert workers
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert alive == []

    finished = sorted(cells.glob("*.csv"))
    assert 1 <= len(finished) < 6, "the sweep was not stopped part-way"
    # Nothing but the manifest, the cell list and finished cells; no temporary files.
    assert hidden_files(tmp_path) == []
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == sorted(
        ["sweep.json", "cells.csv", "cells", *(f"cells/{p.name}" for p in finished)]
    )
    for p in finished:
        assert p.read_bytes() == (reference / "cells" / p.name).read_bytes()
    stamps = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in finished}

    res = neurotrack(*sweep_args(out, "--workers", "2", "--chunk", "32"), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"{6 - len(finished)} cells run, {len(finished)} already done" in res.stderr
    assert {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in finished} == stamps
    assert (out / "runs.csv").read_bytes() == (reference / "runs.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()
    assert hidden_files(tmp_path) == []

    # A third run has nothing left to do and rewrites no cell.
    stamps = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in cells.glob("*.csv")}
    res = neurotrack(*sweep_args(out, "--workers", "2"), cwd=tmp_path)
    assert res.returncode == 0 and "0 cells run, 6 already done" in res.stderr
    assert {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in cells.glob("*.csv")} == stamps


def test_describe_ignores_nan():
    stats = describe(np.array([1.0, np.nan, 3.0, 2.0]), ["mean", "std", "p50", "min"])
    assert stats == {"count": 3, "mean": 2.0, "std": 1.0, "p50": 2.0, "min": 1.0}
    empty = describe(np.array([np.nan]), ["mean", "std"])
    assert empty["count"] == 0 and np.isnan(empty["mean"]) and np.isnan(empty["std"])
    assert np.isnan(describe(np.array([4.0]), ["std"])["std"])


def test_cell_file_that_does_not_match_the_plan_is_refused(tmp_path):
    plan = plan_sweep("report", {"controller.c2": (5, 20)}, 2, {"sim.duration": 1.0})
    run_sweep(plan, tmp_path / "s", workers=1, figures=False)
    cell = tmp_path / "s" / "cells" / "cell-001.csv"
    text = cell.read_text()
    changed = text.replace("\ncell-001,20.0,1,", "\ncell-001,20.0,7,")
    assert changed != text
    cell.write_text(changed)
    with pytest.raises(SweepError, match="cell-001.csv"):
        run_sweep(plan, tmp_path / "s", workers=1, figures=False)
    # Removing the file recomputes the cell, and the table is whole again.
    cell.unlink()
    outcome = run_sweep(plan, tmp_path / "s", workers=1, figures=False)
    assert (outcome.computed, outcome.skipped) == (1, 1)
    assert cell.read_text() == text
    assert (tmp_path / "s" / "runs.csv").read_text().count("\n") == 1 + 2 * 2


def test_parquet_holds_the_same_table_when_pyarrow_is_installed(tmp_path):
    import pyarrow.parquet as pq  # in the test extra: this test must run, not skip

    poses = ([0.0, 0.0, 0.0], [0.5, -0.5, 0.1])
    plan = plan_sweep(
        "report", {"controller.c2": (5, 20), "initial.pose": poses}, 3, {"sim.duration": 1.0}
    )
    run_sweep(plan, tmp_path / "s", workers=1, figures=False)
    rows = read_csv(tmp_path / "s" / "runs.csv")
    table = pq.read_table(tmp_path / "s" / "runs.parquet").to_pydict()
    assert list(table) == list(rows[0])
    assert table["cell"] == [r["cell"] for r in rows]
    assert table["controller.c2"] == [
        c.values["controller.c2"] for c in plan.cells for _ in range(3)
    ]
    assert table["initial.pose"] == [c.values["initial.pose"] for c in plan.cells for _ in range(3)]
    assert table["seed"] == [int(r["seed"]) for r in rows]
    parquet = np.array([[np.nan if v is None else v for v in table[m]] for m in METRICS]).T
    np.testing.assert_array_equal(parquet, metric_array(rows))
