"""Cold and warm wall times of `neurotrack run`, `montecarlo` and `tune` (issue 16, item 6).

Run:  python benchmarks/bench_startup.py [--repeats R]

Each command runs in a fresh process, as a user types it. "Cold" is its first run with an empty
numba cache (a new ``NUMBA_CACHE_DIR`` per command, so the project's own cache is neither used
nor touched): what the first use after a fresh install costs, nearly all of it numba compiling
the kernels the command needs. "Warm" is the same command again, loading those kernels from
that cache. Outputs go to a temporary directory.

The last row, "presets", is ``neurotrack run --no-plots`` of each preset but the MuJoCo ones,
one process after the other on one cache, as a user trying them in turn. Two of them use
features of the loop that the others do not (``encoders`` the encoders + gyro sensor,
``faults`` the replay and the gate reset), so the nine compile three loops, and the kernels
those loops share are compiled once.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_core import cpu_model

PRESETS = ("actuated", "encoders", "faults", "figure8", "line", "noisy", "report",
           "sharp_turn", "velocity_jump")  # fmt: skip
"""The presets of the "presets" row: all but the two MuJoCo ones."""


def commands(out: Path) -> dict[str, list[list[str]]]:
    """The command lines timed, each writing under ``out``; a row's lines run in turn."""
    return {
        "run": [["run", "--quiet", "--out", str(out / "run")]],
        "montecarlo": [["montecarlo", "--runs", "100", "--quiet", "--out", str(out / "mc")]],
        "tune": [[
            "tune", "report", "--param", "controller.c1=0.5:5", "--objective", "position_rmse",
            "--trials", "8", "--runs-per-trial", "4", "--quiet", "--out", str(out / "tune"),
        ]],
        "presets": [
            ["run", name, "--no-plots", "--quiet", "--out", str(out / "presets" / name)]
            for name in PRESETS
        ],
    }  # fmt: skip


def wall(lines: list[list[str]], cache: Path) -> float:
    """Wall time of ``python -m neurotrack.cli argv`` for each argv of ``lines`` in turn, with
    numba's cache in ``cache``, s."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "MPLBACKEND": "Agg"}
    t0 = time.perf_counter()
    for argv in lines:
        subprocess.run([sys.executable, "-m", "neurotrack.cli", *argv], env=env, check=True)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="cold/warm pairs per command")
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}"
    )
    print(f"{'command':<12}{'cold (s)':>10}{'warm (s)':>10}")
    for name in ("run", "montecarlo", "tune", "presets"):
        colds, warms = [], []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                root = Path(tmp)
                colds.append(wall(commands(root / "cold")[name], root / "cache"))
                warms.append(wall(commands(root / "warm")[name], root / "cache"))
        print(f"{name:<12}{min(colds):>10.1f}{min(warms):>10.1f}")


if __name__ == "__main__":
    main()
