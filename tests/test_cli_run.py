"""`neurotrack run` and `neurotrack list` on good input: files, contents, reproducibility."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from neurotrack import COLUMNS, load_run, load_scenario, preset_names, simulate
from neurotrack.cli import app

runner = CliRunner()


def _invoke(*args):
    result = runner.invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result


def test_run_writes_the_files_and_figures(tmp_path):
    out = tmp_path / "run"
    _invoke("run", "report", "--out", str(out), "--set", "sim.duration=3.0", "--quiet")
    assert sorted(p.name for p in out.iterdir()) == [
        "figures",
        "metrics.json",
        "neurotrack.json",
        "scenario.toml",
        "timeseries.csv",
    ]
    from neurotrack.plots import FIGURES

    pngs = sorted(p.name for p in (out / "figures").iterdir())
    assert pngs == sorted(f"{stem}.png" for stem in FIGURES)
    assert all((out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for name in pngs)
    bare = tmp_path / "bare"
    _invoke(
        "run", "report", "--out", str(bare), "--set", "sim.duration=1.0", "--quiet", "--no-plots"
    )
    assert sorted(p.name for p in bare.iterdir()) == [
        "metrics.json",
        "neurotrack.json",
        "scenario.toml",
        "timeseries.csv",
    ]
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    expected = simulate(load_scenario("report", overrides={"sim.duration": 3.0}))
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert np.array_equal(data, expected.data, equal_nan=True)
    metrics = json.loads((out / "metrics.json").read_text())
    for name, value in expected.metrics().items():
        if value is None:
            assert metrics[name] is None
        else:
            assert metrics[name] == pytest.approx(value, rel=0, abs=0)
    # No temporary directories are left beside the output.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare", "run"]


def test_resolved_scenario_reproduces_the_run(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    _invoke(
        "run",
        "velocity_jump",
        "--out",
        str(first),
        "--seed",
        "5",
        "--set",
        "controller.kind=conventional",
        "--set",
        "initial.pose=[-2.0,-1.0,0.3]",
        "--set",
        "sim.duration=4.0",
        "--quiet",
    )
    _invoke("run", str(first / "scenario.toml"), "--out", str(second), "--quiet")
    assert (first / "timeseries.csv").read_bytes() == (second / "timeseries.csv").read_bytes()
    assert (first / "metrics.json").read_bytes() == (second / "metrics.json").read_bytes()
    scn = load_run(second).scenario
    assert scn.controller.kind == "conventional"
    assert scn.initial.pose == [-2.0, -1.0, 0.3]
    assert scn.sim.seed == 5


def test_rerun_replaces_the_output(tmp_path):
    out = tmp_path / "run"
    _invoke(
        "run", "report", "--out", str(out), "--set", "sim.duration=1.0", "--quiet", "--no-plots"
    )
    (out / "stale.txt").write_text("old")
    _invoke(
        "run", "report", "--out", str(out), "--set", "sim.duration=2.0", "--quiet", "--no-plots"
    )
    assert not (out / "stale.txt").exists()
    assert load_run(out).t[-1] == pytest.approx(2.0)


def test_json_output_is_the_metrics(tmp_path):
    res = _invoke(
        "run", "report", "--out", str(tmp_path / "j"), "--json", "--set", "sim.duration=2.0"
    )
    printed = json.loads(res.stdout)
    expected = simulate(load_scenario("report", overrides={"sim.duration": 2.0})).metrics()
    assert set(printed) == set(expected)
    assert printed["velocity_jump"] == expected["velocity_jump"]


def test_list_names_every_preset():
    res = _invoke("list")
    for name in preset_names():
        assert name in res.stdout
    assert {"report", "velocity_jump"} <= set(preset_names())


def test_console_script_default_scenario(tmp_path):
    """The installed `neurotrack` script runs the default preset (the README's command)."""
    exe = shutil.which("neurotrack")
    cmd = [exe] if exe else [sys.executable, "-m", "neurotrack.cli"]
    proc = subprocess.run(
        cmd + ["run", "--out", str(tmp_path / "d"), "--set", "sim.duration=2.0"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "position_rmse" in proc.stdout
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert math.isfinite(m["position_rmse"])


def test_plot_redraws_and_animate_writes_a_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "run"
    _invoke(
        "run", "report", "--out", str(out), "--set", "sim.duration=2.0", "--quiet", "--no-plots"
    )
    _invoke("plot", str(out))
    assert len(list((out / "figures").glob("*.png"))) >= 9
    gif = tmp_path / "run.gif"
    _invoke("animate", str(out), "--out", str(gif), "--frames", "12")
    with Image.open(gif) as im:
        assert im.n_frames == 12


def test_show_prints_the_preset_and_validate_accepts_it(tmp_path):
    from neurotrack.scenario import preset_text

    res = _invoke("show", "faults")
    assert res.stdout == preset_text("faults")
    path = tmp_path / "mine.toml"
    path.write_text(res.stdout)
    res = _invoke("validate", str(path))
    assert "valid scenario" in res.stdout
    assert load_scenario(path) == load_scenario("faults").model_copy(update={"name": "faults"})


@pytest.mark.parametrize(
    "args, needle",
    [
        (["plot", "nowhere"], "not a run directory"),
        (["animate", "nowhere", "--out", "x.gif"], "not a run directory"),
        (["animate", ".", "--out", "x.avi"], ".gif or .mp4"),
        (["show", "nothing"], "presets:"),
        (["validate", "missing.toml"], "file not found"),
    ],
)
def test_surface_commands_reject_bad_input(tmp_path, args, needle):
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert needle in res.output and "Traceback" not in res.output
