"""Batched Monte Carlo throughput, memory and scaling (issue: scale).

Run:  python benchmarks/bench_batch.py [--steps T] [--max-n N] [--memory N T]

1. Robot-steps per second of the full loop (plant + KF + UKF + bioinspired + torque, noise
   drawn every step) for one robot and for 10⁴ robots, each next to the FilterPy-built loop
   (filterpy_loop.py) measured in the same run, with the ratio.
2. Wall time against N = 1, 10, …, ``--max-n`` robots of T steps (a table, and a figure
   written to benchmarks/scaling.png).
3. With ``--memory N T``: the peak resident memory of one batch of N robots × T steps,
   measured in a fresh process (``ru_maxrss``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np
from bench_core import cpu_model
from filterpy_loop import filterpy_loop

from neurotrack import load_scenario, simulate
from neurotrack.batch import simulate_batch
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import run_loop
from neurotrack.lowering import kernel_inputs


def scenario(steps: int):
    return load_scenario("report", overrides={"sim.duration": steps * 0.01})


def filterpy_rate(steps: int) -> float:
    s = scenario(steps)
    # The kernels it calls compile on a cold numba cache: not part of the FilterPy loop's time.
    filterpy_loop(scenario(5))
    t0 = time.perf_counter()
    filterpy_loop(s)
    return steps / (time.perf_counter() - t0)


def single_rate(steps: int) -> float:
    args = kernel_inputs(scenario(steps))
    log = np.zeros((args[0].sim.n_steps + 1, N_COLUMNS))
    run_loop(*args, log)
    t0 = time.perf_counter()
    run_loop(*args, log)
    return args[0].sim.n_steps / (time.perf_counter() - t0)


def simulate_rate(repeats: int = 5) -> float:
    """Steps per second of ``simulate()`` on the 30 s report preset, best of ``repeats``: the
    whole call (validation, lowering, the loop, the record)."""
    s = load_scenario("report")
    simulate(s)
    best = min(_timed(lambda: simulate(s)) for _ in range(repeats))
    return s.n_steps / best


def _timed(call) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def batch_time(n: int, steps: int) -> float:
    s = scenario(steps)
    simulate_batch(s, n_runs=min(n, 4))  # warm
    t0 = time.perf_counter()
    simulate_batch(s, n_runs=n)
    return time.perf_counter() - t0


def memory_child(n: int, steps: int) -> None:
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    simulate_batch(scenario(steps), n_runs=n)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "n": n,
                "steps": steps,
                "peak_mb": peak / 1024,
                "before_mb": before / 1024,
                "wall_s": wall,
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="steps per robot")
    parser.add_argument("--max-n", type=int, default=100_000)
    parser.add_argument("--memory", type=int, nargs=2, metavar=("N", "T"))
    parser.add_argument("--memory-child", type=int, nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        memory_child(*args.memory_child)
        return
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}"
    )
    if args.memory:
        out = subprocess.run(
            [sys.executable, __file__, "--memory-child", *map(str, args.memory)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        m = json.loads(out.strip().splitlines()[-1])
        print(
            f"peak memory, {m['n']} robots x {m['steps']} steps: {m['peak_mb']:.0f} MB "
            f"(process before the batch: {m['before_mb']:.0f} MB), wall {m['wall_s']:.1f} s"
        )
        return
    fp = filterpy_rate(2000)
    one = single_rate(200_000)
    whole = simulate_rate()
    t = batch_time(10_000, args.steps)
    many = 10_000 * args.steps / t
    print(
        f"{'full loop (plant + KF + UKF + bioinspired + torque)':<54}{'robot-steps/s':>14}"
        f"{'vs FilterPy':>12}"
    )
    print(f"{'FilterPy objects in a Python loop, 1 robot':<54}{fp:>14.3e}{1:>11.0f}x")
    print(f"{'neurotrack, 1 robot (run_loop, 2000 s)':<54}{one:>14.3e}{one / fp:>11.0f}x")
    label = "neurotrack, 1 robot (simulate(), report 30 s)"
    print(f"{label:<54}{whole:>14.3e}{whole / fp:>11.0f}x")
    print(f"{'neurotrack, 10^4 robots (a thread per core)':<54}{many:>14.3e}{many / fp:>11.0f}x")
    print("targets (issue 16): simulate() >= 2e6; 10^4 robots >= 1e7 (about 4500x FilterPy)")
    sizes = [n for n in (1, 10, 100, 1_000, 10_000, 100_000) if n <= args.max_n]
    walls = []
    print(f"\n{'N robots':>10}{'wall (s)':>12}{'robot-steps/s':>16}   ({args.steps} steps each)")
    for n in sizes:
        w = batch_time(n, args.steps)
        walls.append(w)
        print(f"{n:>10}{w:>12.3f}{n * args.steps / w:>16.3e}")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    ax.loglog(sizes, walls, "o-", label="measured")
    ax.loglog(
        sizes, [walls[-1] * n / sizes[-1] for n in sizes], "--", color="0.6", label="linear in N"
    )
    ax.set_xlabel("robots N")
    ax.set_ylabel("wall time (s)")
    ax.set_title(f"simulate_batch, {args.steps} steps per robot, {os.cpu_count()} cores")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "scaling.png")
    fig.savefig(path)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
