"""Monte Carlo: the files, statistics equal to numpy's over runs.csv, bands that are the
runs' own errors, and results that do not depend on the workers or the chunk size."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.experiments import MC_STATS, default_keep_every, montecarlo_runs_csv, run_montecarlo
from neurotrack.io.experiments import write_montecarlo
from neurotrack.layout import METRIC_NAMES as METRICS

OVERRIDES = {"sim.duration": 3.0}


def neurotrack(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "neurotrack.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def read_runs(path: Path) -> tuple[list[dict[str, str]], np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows, np.array([[float(r[m]) if r[m] else np.nan for m in METRICS] for r in rows])


@pytest.fixture(scope="module")
def mc():
    return run_montecarlo(load_scenario("report", OVERRIDES), 24, workers=1)


def test_cli_writes_the_files_and_the_statistics_of_runs_csv(tmp_path):
    out = tmp_path / "mc"
    res = neurotrack(
        "montecarlo",
        "report",
        "--runs",
        "40",
        "--seed",
        "5",
        "--set",
        "sim.duration=3.0",
        "--workers",
        "1",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    parquet = ["runs.parquet"] if importlib.util.find_spec("pyarrow") else []
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == sorted(
        [
            "bands.csv",
            "figures",
            "figures/mc_error_band.png",
            "figures/mc_histograms.png",
            "figures/mc_nees.png",
            "neurotrack.json",
            "runs.csv",
            "scenario.toml",
            "summary.json",
            *parquet,
        ]
    )
    assert all(
        (out / "figures" / f).stat().st_size > 10_000
        for f in ("mc_error_band.png", "mc_histograms.png", "mc_nees.png")
    )
    assert [p.name for p in tmp_path.iterdir()] == ["mc"]  # no temporary left beside

    rows, runs = read_runs(out / "runs.csv")
    assert [int(r["seed"]) for r in rows] == list(range(5, 45))
    # The rows are the batch kernel's runs of the saved scenario, bit for bit.
    scenario = load_scenario(out / "scenario.toml")
    batch = simulate_batch(scenario, n_runs=40)
    np.testing.assert_array_equal(runs, batch.metrics)
    assert [r["diverged"] == "True" for r in rows] == list(batch.diverged)
    single = simulate(load_scenario("report", {**OVERRIDES, "sim.seed": 17})).metrics()
    for name in METRICS:
        expected = np.nan if single[name] is None else single[name]
        np.testing.assert_array_equal(runs[12, METRICS.index(name)], expected)

    summary = json.loads((out / "summary.json").read_text())
    assert (summary["runs"], summary["first_seed"], summary["diverged"]) == (40, 5, 0)
    assert list(summary["metrics"]) == list(METRICS)
    for j, name in enumerate(METRICS):
        stats = summary["metrics"][name]
        values = runs[:, j][np.isfinite(runs[:, j])]
        assert stats["count"] == values.size
        if values.size == 0:
            assert all(stats[s] is None for s in MC_STATS)
            continue
        expected = {
            "mean": np.mean(values),
            "std": np.std(values, ddof=1),
            "min": np.min(values),
            "max": np.max(values),
            **{f"p{q}": np.percentile(values, q) for q in (5, 25, 50, 75, 95)},
        }
        for stat in MC_STATS:
            np.testing.assert_allclose(
                stats[stat], expected[stat], rtol=1e-12, atol=0, err_msg=f"{name} {stat}"
            )
    # Metrics vary from run to run: the statistics are not of one repeated run.
    assert summary["metrics"]["position_rmse"]["std"] > 0


def test_json_output_and_bad_input(tmp_path):
    res = neurotrack(
        "montecarlo",
        "report",
        "--runs",
        "3",
        "--set",
        "sim.duration=1.0",
        "--no-plots",
        "--json",
        "--out",
        str(tmp_path / "mc"),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    printed = json.loads(res.stdout)
    assert printed == json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert not (tmp_path / "mc" / "figures").exists()
    for args, piece in ((["--set", "robot.mas=3"], "robot.mas"), (["--runs", "0"], "--runs")):
        res = neurotrack(
            "montecarlo", "report", *args, "--out", str(tmp_path / "bad"), cwd=tmp_path
        )
        assert res.returncode == 2 and piece in res.stderr, res.stderr
        assert "Traceback" not in res.stderr
        assert not (tmp_path / "bad").exists()


def test_workers_and_chunks_do_not_change_the_results(mc, tmp_path):
    scenario = load_scenario("report", OVERRIDES)
    pooled = run_montecarlo(scenario, 24, workers=2, chunk=7)
    for name in ("seeds", "metrics", "diverged", "t", "position_error", "nees"):
        np.testing.assert_array_equal(getattr(pooled, name), getattr(mc, name), err_msg=name)
    write_montecarlo(mc, tmp_path / "one", figures=False)
    write_montecarlo(pooled, tmp_path / "two", figures=False)
    for name in ("runs.csv", "summary.json", "bands.csv", "scenario.toml"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()


def test_kept_rows_are_the_runs_errors_and_the_bands_their_spread(mc):
    scenario = mc.scenario
    k = default_keep_every(scenario.n_steps)
    assert k == 2 and mc.t.size == scenario.n_steps // k + 1
    np.testing.assert_allclose(mc.t, np.arange(mc.t.size) * k * scenario.sim.dt)
    # Run 4 (seed 4) against a single run: the kept rows are its position error and NEES.
    single = simulate(load_scenario("report", {**OVERRIDES, "sim.seed": 4}))
    rows = np.arange(mc.t.size) * k
    np.testing.assert_array_equal(
        mc.position_error[4], np.hypot(single["e_d"], single["e_l"])[rows]
    )
    np.testing.assert_array_equal(mc.nees[4], single["nees"][rows])
    p5, p50, p95 = mc.error_band()
    np.testing.assert_allclose(p50, np.median(mc.position_error, axis=0), rtol=1e-15)
    np.testing.assert_allclose(p5, np.percentile(mc.position_error, 5, axis=0), rtol=1e-15)
    assert np.all(p5 <= p50) and np.all(p50 <= p95) and np.any(p5 < p95)
    mean, lo, hi, count = mc.nees_band()
    assert np.all(count == 24)
    np.testing.assert_allclose(mean, mc.nees.mean(axis=0), rtol=1e-14)
    np.testing.assert_allclose(lo, chi2.ppf(0.025, 72) / 24)
    np.testing.assert_allclose(hi, chi2.ppf(0.975, 72) / 24)
    assert lo[0] < 3.0 < hi[0]


def test_oracle_has_no_nees_and_still_writes(tmp_path):
    scenario = load_scenario("report", {**OVERRIDES, "estimator.kind": "oracle"})
    oracle = run_montecarlo(scenario, 4, workers=1)
    assert oracle.summary()["metrics"]["nees_mean"]["count"] == 0
    write_montecarlo(oracle, tmp_path / "o")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["metrics"]["nees_mean"]["mean"] is None
    assert (tmp_path / "o" / "figures" / "mc_nees.png").is_file()
    text = (tmp_path / "o" / "runs.csv").read_text()
    assert text == montecarlo_runs_csv(oracle)
    assert text.splitlines()[1].split(",")[METRICS.index("nees_mean") + 2] == ""


def test_parquet_holds_the_same_table_when_pyarrow_is_installed(mc, tmp_path):
    import pyarrow.parquet as pq  # in the test extra: this test must run, not skip

    write_montecarlo(mc, tmp_path / "mc", figures=False)
    table = pq.read_table(tmp_path / "mc" / "runs.parquet").to_pydict()
    assert list(table) == ["seed", "diverged", *METRICS]
    assert table["seed"] == list(mc.seeds)
    parquet = np.array([[np.nan if v is None else v for v in table[m]] for m in METRICS]).T
    np.testing.assert_array_equal(parquet, mc.metrics)
