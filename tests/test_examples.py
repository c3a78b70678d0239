"""The examples run (shortened) and print what they promise."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script, *args, cwd):
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_quickstart(tmp_path):
    out = _run("quickstart.py", "--duration", "3", "--out", str(tmp_path / "q"), cwd=tmp_path)
    assert "pose_estimate_rmse" in out
    assert (tmp_path / "q" / "timeseries.csv").is_file()
    assert list((tmp_path / "q").glob("fig6_path.png"))


def test_compare_controllers(tmp_path):
    out = _run("compare_controllers.py", "--duration", "10", cwd=tmp_path)
    assert "velocity_jump" in out and "% smaller" in out


def test_python_controller(tmp_path):
    out = _run("python_controller.py", "--duration", "3", "--rate", "20", cwd=tmp_path)
    rows = [line.split() for line in out.splitlines() if "python" in line]
    assert len(rows) == 3
    for name, _, mine, _, compiled in rows:
        assert abs(float(mine) - float(compiled)) <= 1e-6 * abs(float(compiled)), name


def test_gym_bioinspired(tmp_path):
    out = _run("gym_bioinspired.py", "--duration", "3", "--rate", "20", cwd=tmp_path)
    rows = [line.split() for line in out.splitlines() if "policy" in line]
    assert len(rows) > 20
    for name, _, mine, _, compiled in rows:
        # The policy's run is the compiled law's, bit for bit (repr round-trips a float).
        assert mine == compiled, name
