"""Full closed loop with KF + UKF: neurotrack's compiled loop against a FilterPy-built loop.

Run:  python benchmarks/bench_estimation.py [--steps N] [--filterpy-steps M]

The FilterPy loop (``filterpy_loop.py``) is what a user of FilterPy would write: FilterPy's
KF and UKF objects in a Python loop calling neurotrack's controller and plant kernels.  It
runs the report preset; its trajectory is checked against ours in the same run, so both
loops compute the same thing.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np
from bench_core import cpu_model
from filterpy_loop import filterpy_loop

from neurotrack import load_scenario, simulate
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import run_loop
from neurotrack.lowering import kernel_inputs


def ours(steps: int, repeats: int = 3) -> float:
    scenario = load_scenario("report", overrides={"sim.duration": steps * 0.01})
    args = kernel_inputs(scenario)
    log = np.zeros((args[0].sim.n_steps + 1, N_COLUMNS))
    run_loop(*args, log)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_loop(*args, log)
        best = min(best, time.perf_counter() - t0)
    return args[0].sim.n_steps / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--filterpy-steps", type=int, default=2_000)
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}"
    )
    scenario = load_scenario("report", overrides={"sim.duration": args.filterpy_steps * 0.01})
    reference = simulate(scenario)
    # The kernels it calls compile on a cold numba cache: not part of the FilterPy loop's time.
    filterpy_loop(load_scenario("report", overrides={"sim.duration": 0.05}))
    t0 = time.perf_counter()
    poses, _ = filterpy_loop(scenario)
    fp_rate = args.filterpy_steps / (time.perf_counter() - t0)
    diff = poses - np.stack([reference["x"], reference["y"], reference["theta"]], axis=1)
    diff[:, 2] = (diff[:, 2] + np.pi) % (2 * np.pi) - np.pi
    gap = np.abs(diff).max()
    print(f"same trajectory: max |pose(FilterPy loop) - pose(neurotrack)| = {gap:.2e}")
    rate = ours(args.steps)
    print(f"{'loop (plant + KF + UKF + bioinspired + torque)':<50}{'steps/s':>12}")
    print(f"{'FilterPy objects in a Python loop':<50}{fp_rate:>12.3e}")
    print(f"{'neurotrack compiled loop':<50}{rate:>12.3e}")
    print(f"{'ratio':<50}{rate / fp_rate:>12.0f}x")
    print("target: >= 1e6 steps/s for one robot with KF + UKF")


if __name__ == "__main__":
    main()
