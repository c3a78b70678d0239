"""Comparisons: identical noise across variants, the table, the command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from neurotrack import compare, load_scenario
from neurotrack.cli import app
from neurotrack.compare import TABLE_METRICS, variants
from neurotrack.scenario import ScenarioError

runner = CliRunner()


def test_every_variant_gets_the_same_noise():
    """The readings' errors are the noise draws themselves: with no outliers and no
    latency they must be identical across controllers and estimators (to the rounding
    of truth + noise - truth; other draws would differ by ~σ = 0.02)."""
    scenario = load_scenario("report", overrides={"sim.duration": 5.0, "sensors.pose_dropout": 0.2})
    comp = compare(scenario, controllers=["bioinspired", "conventional"], estimators=["ukf", "ekf"])
    assert list(comp.results) == [
        "bioinspired/ukf",
        "bioinspired/ekf",
        "conventional/ukf",
        "conventional/ekf",
    ]
    noise = [(r["z_v"] - r["v"], r["z_x"] - r["x"]) for r in comp.results.values()]
    for twist, pose in noise[1:]:
        np.testing.assert_allclose(twist, noise[0][0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(pose, noise[0][1], rtol=0, atol=1e-14)
        assert np.array_equal(np.isnan(pose), np.isnan(noise[0][1]))
    # ... while the runs themselves differ.
    first, second = list(comp.results.values())[:3:2]
    assert not np.array_equal(first["v_cmd"], second["v_cmd"])


def test_table_rows_are_the_runs_metrics():
    comp = compare(
        load_scenario("velocity_jump", overrides={"sim.duration": 5.0}),
        controllers=["bioinspired", "conventional"],
    )
    rows = comp.table()
    assert [r["label"] for r in rows] == ["bioinspired", "conventional"]
    for row, result in zip(rows, comp.results.values()):
        m = result.metrics()
        assert all(row[k] == m[k] for k in TABLE_METRICS)
    assert rows[0]["velocity_jump"] < 0.2 * rows[1]["velocity_jump"]


@pytest.mark.parametrize(
    "kwargs", [{}, {"controllers": ["fuzzy"]}, {"estimators": []}, {"estimators": ["ukf", "ukf"]}]
)
def test_bad_variant_lists(kwargs):
    with pytest.raises(ScenarioError):
        variants(load_scenario("report"), **kwargs)


def test_cli_compare_writes_table_runs_and_figures(tmp_path):
    out = tmp_path / "cmp"
    res = runner.invoke(
        app,
        [
            "compare",
            "velocity_jump",
            "--controllers",
            "bioinspired,conventional",
            "--out",
            str(out),
            "--set",
            "sim.duration=4.0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "velocity_jump" in res.stdout
    with open(out / "comparison.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["label"] for r in rows] == ["bioinspired", "conventional"]
    for label in ("bioinspired", "conventional"):
        metrics = json.loads((out / label / "metrics.json").read_text())
        row = next(r for r in rows if r["label"] == label)
        assert float(row["velocity_jump"]) == metrics["velocity_jump"]
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "compare_commands.png",
        "compare_errors.png",
        "compare_paths.png",
    ]


def test_cli_compare_json_and_errors(tmp_path):
    res = runner.invoke(
        app,
        [
            "compare",
            "report",
            "--estimators",
            "ukf,oracle",
            "--json",
            "--no-plots",
            "--out",
            str(tmp_path / "j"),
            "--set",
            "sim.duration=2.0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert [r["label"] for r in json.loads(res.stdout)] == ["ukf", "oracle"]
    bad = runner.invoke(
        app, ["compare", "report", "--controllers", "pid", "--out", str(tmp_path / "bad")]
    )
    assert bad.exit_code == 2
    assert "allowed: bioinspired, conventional" in bad.output
    assert "Traceback" not in bad.output and not (tmp_path / "bad").exists()


@pytest.mark.parametrize(
    "key, value",
    [("controllers", "lqr"), ("estimators", "ukf"), ("plants", "ideal"), ("controllers", "x")],
)
def test_a_bare_string_is_refused_not_split_into_letters(key, value):
    with pytest.raises(ScenarioError, match=rf"^{key}: expected a list of names") as info:
        compare(load_scenario("report"), **{key: value})
    assert f"{key}=[{value!r}]" in str(info.value)


@pytest.mark.parametrize("value", [3, ["lqr", 3], [None], {"lqr": 1}])
def test_names_must_be_a_sequence_of_strings(value):
    with pytest.raises(ScenarioError, match=r"^controllers: expected a list of names \(str\)"):
        variants(load_scenario("report"), controllers=value)


def test_a_changed_scenario_is_validated_again():
    base = load_scenario("report")
    bad = base.model_copy(update={"robot": base.robot.model_copy(update={"mass": -1.0})})
    with pytest.raises(ScenarioError, match=r"robot\.mass"):
        compare(bad, controllers=["bioinspired", "conventional"])
