"""The controller benchmark: paired statistics equal to scipy's, common random numbers,
suites and overlays, byte-identical tables, the command line's files and refusals."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats
from typer.testing import CliRunner

from neurotrack.cli import app
from neurotrack.experiments import benchmark as bm
from neurotrack.experiments.benchmark import (
    KEY_METRICS,
    LEADERBOARD_COLUMNS,
    BenchmarkError,
    leaderboard_rows,
    load_suite,
    paired_interval,
    plan_benchmark,
    rank_order,
    run_benchmark,
    t_interval,
)
from neurotrack.io.benchmark import FILES, write_benchmark
from neurotrack.layout import METRIC_NAMES
from neurotrack.outputs import MANIFEST
from neurotrack.scenario import load_scenario, with_overrides
from neurotrack.simulate import simulate

runner = CliRunner()


# --- statistics -------------------------------------------------------------------------


def test_paired_interval_is_ttest_rel_and_sees_a_difference_the_unpaired_one_cannot():
    """a = base + 0.1 + ε₁, b = base + ε₂ with var(base) ≫ var(ε): the shared component
    cancels in the paired differences only."""
    rng = np.random.default_rng(11)
    base = rng.normal(0.0, 1.0, 40)
    a = base + 0.1 + rng.normal(0.0, 0.01, 40)
    b = base + rng.normal(0.0, 0.01, 40)
    paired = paired_interval(a, b)
    low, high = stats.ttest_rel(a, b).confidence_interval(0.95)
    assert paired.n == 40
    assert paired.low == pytest.approx(low, abs=1e-12)
    assert paired.high == pytest.approx(high, abs=1e-12)
    assert paired.mean == pytest.approx(np.mean(a - b), abs=1e-15)
    assert paired.low > 0.0  # the difference is seen ...
    welch = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch.low < 0.0 < welch.high  # ... and drowned in the shared noise unpaired


def test_one_sample_interval_is_scipys():
    x = np.random.default_rng(3).normal(2.0, 0.5, 17)
    x[[2, 9]] = np.nan
    s = t_interval(x)
    finite = x[np.isfinite(x)]
    low, high = stats.ttest_1samp(finite, 0.0).confidence_interval(0.95)
    assert (s.n, s.mean) == (15, pytest.approx(finite.mean(), abs=1e-15))
    assert (s.low, s.high) == (pytest.approx(low, abs=1e-12), pytest.approx(high, abs=1e-12))


finite_or_nan = st.one_of(st.floats(-1e3, 1e3), st.just(math.nan))


@given(st.lists(st.tuples(finite_or_nan, finite_or_nan), min_size=0, max_size=30))
def test_paired_interval_uses_the_complete_pairs(pairs):
    a = np.array([p[0] for p in pairs], dtype=float)
    b = np.array([p[1] for p in pairs], dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    got = paired_interval(a, b)
    assert got.n == int(both.sum())
    if got.n == 0:
        assert math.isnan(got.mean)
    if got.n < 2:
        assert math.isnan(got.low) and math.isnan(got.high)
        return
    d = a[both] - b[both]
    assert got.mean == pytest.approx(d.mean(), rel=1e-12, abs=1e-9)
    if np.std(d) > 1e-6 * max(1.0, np.abs(d).max()):
        low, high = stats.ttest_rel(a[both], b[both]).confidence_interval(0.95)
        assert got.low == pytest.approx(low, rel=1e-9, abs=1e-9)
        assert got.high == pytest.approx(high, rel=1e-9, abs=1e-9)
    else:  # no spread: a degenerate interval around the mean
        assert got.high - got.low == pytest.approx(0.0, abs=1e-6 * max(1.0, np.abs(d).max()))


def test_ranks_break_ties_by_name_and_put_nan_last():
    ranks = rank_order(["mpc", "lqr", "bioinspired", "conventional"], [0.2, 0.1, math.nan, 0.1])
    assert ranks == {"conventional": 1, "lqr": 2, "mpc": 3, "bioinspired": 4}


def test_leaderboard_rows_pair_each_controller_with_the_baseline():
    rng = np.random.default_rng(5)
    values = rng.normal(1.0, 0.2, (2, 3, 10, 1))  # 2 cells, 3 controllers, 10 seeds
    values[1, 2, 4, 0] = np.nan  # one run diverged ...
    diverged = np.zeros((2, 3, 10), dtype=bool)
    diverged[1, 2, 4] = True
    rows = leaderboard_rows(["c0", "c1"], ["x", "base", "y"], "base", ["m"], values, diverged)
    assert [(r.cell, r.controller) for r in rows] == [
        (c, k) for c in ("c0", "c1") for k in ("x", "base", "y")
    ]
    for r in rows:
        i, k = ["c0", "c1"].index(r.cell), ["x", "base", "y"].index(r.controller)
        assert r.stats == t_interval(values[i, k, :, 0])
        if r.controller == "base":
            assert r.diff.n == 0 and math.isnan(r.diff.mean)
        else:
            assert r.diff == paired_interval(values[i, k, :, 0], values[i, 1, :, 0])
        assert len(r.cells()) == len(LEADERBOARD_COLUMNS)
    last = rows[-1]
    assert (last.stats.n, last.diff.n, last.diverged) == (9, 9, 1)  # ... and is left out


# --- suites and overlays ----------------------------------------------------------------


def _same_but_the_name(a, b) -> None:
    da, db = a.model_dump(), b.model_dump()
    for d in (da, db):
        d.pop("name")
        d.pop("description")
    assert da == db


@pytest.mark.parametrize("variant", ["noisy", "faults", "actuated"])
def test_overlays_turn_the_report_into_its_sensing_preset(variant):
    """The overlays copy the sensing, noise and estimator settings (the robot and actuator
    for "actuated") of the presets of the same name, whose trajectory is the report's."""
    overlay = load_suite("default").variants[variant]
    _same_but_the_name(with_overrides(load_scenario("report"), overlay), load_scenario(variant))


def test_default_suite_is_every_trajectory_under_every_variant():
    suite = load_suite("default")
    assert list(suite.trajectories) == ["report", "line", "figure8", "sharp_turn", "velocity_jump"]
    assert list(suite.variants) == ["nominal", "noisy", "faults", "actuated"]
    assert list(suite.controllers) == list(bm.DEFAULT_CONTROLLERS)
    assert (suite.baseline, suite.seeds, suite.seed_base) == ("bioinspired", 64, 0)
    plan = plan_benchmark(suite, ["conventional", "bioinspired"], seeds=3)
    assert len(plan.cells) == 20
    assert plan.cell_names[:5] == [
        "report-nominal",
        "report-noisy",
        "report-faults",
        "report-actuated",
        "line-nominal",
    ]
    for cell in plan.cells:
        for name in plan.controller_names:
            sc = plan.scenario(cell.name, name)
            assert sc.controller.kind == name
            assert sc.name == cell.trajectory
    assert plan.scenario("velocity_jump-noisy", "bioinspired").estimator.kind == "ukf"
    assert plan.scenario("velocity_jump-nominal", "bioinspired").estimator.kind == "oracle"
    assert plan.key_metrics == tuple(m for m in KEY_METRICS if m in METRIC_NAMES)
    assert set(plan.key_metrics) | set(plan.missing_metrics) == set(KEY_METRICS)


def test_suite_file_with_paths_tables_and_overrides(tmp_path):
    (tmp_path / "mine.toml").write_text('name = "mine"\n[reference]\nkind = "line"\n', "utf-8")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "coarse.toml").write_text(
        "[sensors]\npose_std = 0.05\npose_rate = 5.0\n", "utf-8"
    )
    suite_file = tmp_path / "mine_suite.toml"
    suite_file.write_text(
        'trajectories = ["report", "mine.toml"]\n'
        'variants = ["nominal", "sub/coarse.toml"]\n'
        'baseline = "bioinspired"\n'
        "seeds = 5\n"
        "seed_base = 100\n"
        '[overrides]\n"sensors.pose_rate" = 10.0\nsim = {duration = 2.0}\n'
        "[controllers]\n"
        "bioinspired = {}\n"
        'stiff = {kind = "conventional", c1 = 3.0}\n',
        "utf-8",
    )
    plan = plan_benchmark(load_suite(str(suite_file)))
    assert plan.suite.name == "mine_suite"
    assert plan.cell_names == ["report-nominal", "report-coarse", "mine-nominal", "mine-coarse"]
    assert plan.controller_names == ["bioinspired", "stiff"]
    assert plan.seeds.tolist() == [100, 101, 102, 103, 104]
    stiff = plan.scenario("mine-coarse", "stiff")
    assert (stiff.controller.kind, stiff.controller.c1) == ("conventional", 3.0)
    assert stiff.reference.kind == "line" and stiff.sim.duration == 2.0
    # The variant first, then the suite's overrides.
    assert (stiff.sensors.pose_std, stiff.sensors.pose_rate) == (0.05, 10.0)
    assert plan.scenario("mine-coarse", "bioinspired").controller.c1 == 2.0


@pytest.mark.parametrize(
    ("text", "pieces"),
    [
        ('trajectories = ["report"]\nvariants = ["rainy"]\n', ["rainy", "nominal", "noisy"]),
        ('trajectories = ["report"]\nvariants = ["nominal"]\nruns = 3\n', ["runs", "seeds"]),
        ('trajectories = ["report"]\nvariants = ["nominal"]\nbaseline = "lqr"\n'
         'controllers = ["conventional"]\n', ["lqr", "conventional"]),
        ('trajectories = ["nowhere"]\nvariants = ["nominal"]\n', ["nowhere", "presets"]),
        ('trajectories = []\nvariants = ["nominal"]\n', ["trajectories"]),
        ('trajectories = ["report"]\nvariants = ["nominal"]\n'
         '[controllers]\nbioinspired = {}\nfuzzy = {}\n',
         ["fuzzy", "controller.kind", "bioinspired"]),
    ],
)  # fmt: skip
def test_bad_suites_name_what_is_allowed(tmp_path, text, pieces):
    path = tmp_path / "bad.toml"
    path.write_text(text, "utf-8")
    with pytest.raises(BenchmarkError) as err:
        plan_benchmark(load_suite(path), seeds=2)
    for piece in pieces:
        assert piece in str(err.value)


def test_mpc_without_osqp_is_left_out_with_a_note(monkeypatch):
    monkeypatch.setattr(bm, "package_available", lambda package: False)
    plan = plan_benchmark(load_suite("smoke"), ["bioinspired", "mpc"])
    assert plan.controller_names == ["bioinspired"]
    assert "osqp" in plan.skipped["mpc"] and "neurotrack[mpc]" in plan.skipped["mpc"]
    with pytest.raises(BenchmarkError, match="osqp"):
        plan_benchmark(load_suite("smoke"), ["bioinspired", "mpc"], baseline="mpc")


# --- common random numbers --------------------------------------------------------------


def test_every_controller_sees_the_same_noise_in_a_seed():
    """In a faults cell (dropouts, outliers, 2 steps of pose latency) each reading's error,
    z − the truth when it was taken, and the initial estimate's error are the same for
    two controllers whose runs differ, and change with the seed."""
    suite = load_suite("smoke")
    suite = dataclasses.replace(
        suite, variants=MappingProxyType({"faults": load_suite("default").variants["faults"]})
    )
    plan = plan_benchmark(suite, seeds=2, seed_base=7)
    cell = "report-faults"
    lag = plan.scenario(cell, "bioinspired").sensors.pose_latency
    assert lag == 2

    def noise(controller: str, seed: int) -> list[np.ndarray]:
        r = simulate(with_overrides(plan.scenario(cell, controller), {"sim.seed": seed}))
        return [
            r["z_x"][lag:] - r["x"][:-lag],
            r["z_y"][lag:] - r["y"][:-lag],
            r["z_v"] - r["v"],
            r["z_omega"] - r["omega"],
            np.atleast_1d(r["x_hat"][0] - r["x"][0]),
            r["x"],
        ]

    seed = int(plan.seeds[1])
    first, second = noise("bioinspired", seed), noise("conventional", seed)
    for u, v in zip(first[:-1], second[:-1]):
        assert np.array_equal(np.isnan(u), np.isnan(v))
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-12)
    assert np.abs(first[-1] - second[-1]).max() > 0.05  # the runs themselves differ
    other = noise("bioinspired", seed + 1)
    assert np.nanmax(np.abs(other[2] - first[2])) > 0.01  # another seed, other noise


# --- runs, tables, files ----------------------------------------------------------------


@pytest.fixture(scope="module")
def smoke():
    return run_benchmark(plan_benchmark(load_suite("smoke")))


def test_tables_are_byte_identical_across_runs_and_chunks(smoke, tmp_path):
    again = run_benchmark(plan_benchmark(load_suite("smoke")), chunk=1)
    write_benchmark(smoke, tmp_path / "a", figures=False)
    write_benchmark(again, tmp_path / "b", figures=False)
    for name in ("benchmark.csv", "leaderboard.csv", "leaderboard.md"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == sorted([*FILES, MANIFEST])


def test_runs_are_the_single_runs_with_the_plans_seeds(smoke):
    plan = smoke.plan
    i, k, j = 1, 1, 1
    cell, controller = plan.cell_names[i], plan.controller_names[k]
    single = simulate(
        with_overrides(plan.scenario(cell, controller), {"sim.seed": int(plan.seeds[j])})
    ).metrics()
    expected = np.array([np.nan if single[m] is None else single[m] for m in METRIC_NAMES])
    np.testing.assert_array_equal(smoke.metrics[i, k, j], expected)


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _num(text: str) -> float:
    return float(text) if text else math.nan


def test_cli_writes_every_file_and_the_leaderboard_is_scipys_over_benchmark_csv(tmp_path):
    out = tmp_path / "bench"
    res = runner.invoke(app, ["benchmark", "--suite", "smoke", "--seeds", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == sorted([*FILES, MANIFEST, "figures"])
    plan = plan_benchmark(load_suite("smoke"))
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == sorted(
        ["ranks.png"]
        + [f"forest_{m}.png" for m in plan.key_metrics]
        + [f"distributions_{c}.png" for c in plan.cell_names]
    )
    runs = _read(out / "benchmark.csv")
    assert len(runs) == len(plan.cells) * 2 * 3
    assert list(runs[0]) == ["cell", "controller", "seed", "diverged", *METRIC_NAMES]
    board = _read(out / "leaderboard.csv")
    assert list(board[0]) == list(LEADERBOARD_COLUMNS)
    assert len(board) == len(plan.cells) * 2 * len(plan.key_metrics)
    for row in board:

        def values(controller: str, row=row) -> np.ndarray:
            return np.array(
                [
                    _num(r[row["metric"]])
                    for r in runs
                    if r["cell"] == row["cell"] and r["controller"] == controller
                ]
            )

        mine, base = values(row["controller"]), values("bioinspired")
        assert [int(r) for r in (row["n"], row["diverged"])] == [np.isfinite(mine).sum(), 0]
        assert _num(row["mean"]) == pytest.approx(np.nanmean(mine), rel=1e-12)
        low, high = stats.ttest_1samp(mine[np.isfinite(mine)], 0.0).confidence_interval(0.95)
        assert _num(row["ci_low"]) == pytest.approx(low, rel=1e-9)
        assert _num(row["ci_high"]) == pytest.approx(high, rel=1e-9)
        if row["controller"] != "bioinspired":
            both = np.isfinite(mine) & np.isfinite(base)
            low, high = stats.ttest_rel(mine[both], base[both]).confidence_interval(0.95)
            assert _num(row["diff_low"]) == pytest.approx(low, rel=1e-9)
            assert _num(row["diff_high"]) == pytest.approx(high, rel=1e-9)
    md = (out / "leaderboard.md").read_text("utf-8")
    assert all(f"## {c}" in md for c in plan.cell_names)
    assert "no correction" in md
    assert "seconds" not in md and "timings" not in (out / "leaderboard.csv").read_text("utf-8")


@pytest.mark.parametrize(
    ("args", "pieces"),
    [
        (["--suite", "nightly"], ["nightly", "default", "smoke"]),
        (["--suite", "smoke", "--controllers", "bioinspired,fuzzy"],
         ["fuzzy", "conventional", "pure_pursuit", "lqr", "mpc"]),
        (["--suite", "smoke", "--baseline", "fuzzy"], ["fuzzy", "bioinspired", "conventional"]),
        (["--suite", "smoke", "--controllers", "conventional"], ["bioinspired", "conventional"]),
        (["--suite", "smoke", "--seeds", "0"], ["--seeds"]),
        (["--suite", "missing.toml"], ["missing.toml", "not found"]),
    ],
)  # fmt: skip
def test_bad_names_exit_2_and_write_nothing(tmp_path, args, pieces):
    out = tmp_path / "bench"
    res = runner.invoke(app, ["benchmark", *args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    for piece in pieces:
        assert piece in res.output
    assert list(tmp_path.iterdir()) == []
