"""Single-robot closed-loop throughput (issue: compiled core).

Run:  python benchmarks/bench_core.py [--steps N]

Prints robot-steps per second of the compiled loop (reference + tracking error +
kinematic law + torque law + RK4 plant, the two sensors simulated and logged) for both
laws and both integrators, each the best of several repeats on a warm kernel.  The
estimator is the oracle: see bench_estimation.py for the loop with KF + UKF.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from neurotrack import load_scenario
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import run_loop
from neurotrack.lowering import kernel_inputs


def rate(overrides: dict, steps: int, repeats: int = 5) -> float:
    scenario = load_scenario(
        "report", overrides={**overrides, "sim.duration": steps * 0.01, "estimator.kind": "oracle"}
    )
    args = kernel_inputs(scenario)
    n_steps = args[0].sim.n_steps
    log = np.zeros((n_steps + 1, N_COLUMNS))
    run_loop(*args, log)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_loop(*args, log)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best


def best(fn, repeats: int) -> float:
    """Best wall time of ``fn()`` over the repeats, in s."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}"
    )
    print(f"{'controller':<14}{'integrator':<12}{'steps/s':>14}")
    for controller in ("bioinspired", "conventional"):
        for integrator in ("rk4", "euler"):
            r = rate({"controller.kind": controller, "sim.integrator": integrator}, args.steps)
            print(f"{controller:<14}{integrator:<12}{r:>14.3e}")
    print("target (issue 'core'): >= 2e6 steps/s for the single-robot loop (rk4)")


if __name__ == "__main__":
    main()
