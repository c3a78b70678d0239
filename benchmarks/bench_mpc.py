"""Time per control step of the LTV MPC (neurotrack.control.mpc.Mpc), N = 30, T_m = 0.05 s.

Run:  python benchmarks/bench_mpc.py [--repeats R] [--presets report figure8]

Each repeat is one closed-loop run of the preset's duration: a noise-free kinematic unicycle
(exact arcs, dt = 0.01 s) from the preset's start, the MPC called at 20 Hz (every 5 steps,
one stage) with the command held, as in tests/test_mpc.py. Every ``command()`` call is timed
(perf_counter around the call: error, reference window, A_d/B_d and terminal-cost updates,
OSQP solve, projection). Printed: median and 95th percentile per call, the share spent in
OSQP's solve, ADMM iterations per solve, fallbacks, and the cost of one ``reset()`` (QP set-up).
On the circle (report) the reference twist is constant, so the KKT matrix is factorised once;
on the figure 8 every call updates A_d, B_d and X and refactorises.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from types import SimpleNamespace

import numpy as np
from bench_core import cpu_model

from neurotrack import load_scenario
from neurotrack.control.mpc import Mpc, MpcSettings, terminal_cost
from neurotrack.control.protocol import Estimate, ReferenceState
from neurotrack.reference import reference_from_config, reference_state

DT = 0.01
EVERY = 5


def stand_in(preset: str) -> SimpleNamespace:
    """The preset's reference and start; the MPC's keys (until the schema has them)."""
    sc = load_scenario(preset)
    return SimpleNamespace(reference=sc.reference, initial=sc.initial, sim=sc.sim)


def closed_loop(controller: Mpc, scenario: SimpleNamespace) -> tuple[list[float], float]:
    """One run: the time of every command() call, s, and of the reset, s."""
    t0 = time.perf_counter()
    controller.reset(scenario)
    reset_time = time.perf_counter() - t0
    ref = reference_from_config(scenario.reference)
    x, y, theta = scenario.initial.pose
    v = omega = 0.0
    calls = []
    n = round(scenario.sim.duration / DT)
    for k in range(n + 1):
        if k % EVERY == 0:
            t = k * DT
            r = ReferenceState(*reference_state(ref, t))
            est = Estimate(x, y, theta, v, omega)
            started = time.perf_counter()
            cmd = controller.command(t, est, r)
            calls.append(time.perf_counter() - started)
            v, omega = cmd.v, cmd.omega
        half = 0.5 * omega * DT
        chord = v * DT * (math.sin(half) / half if half != 0.0 else 1.0)
        x += chord * math.cos(theta + half)
        y += chord * math.sin(theta + half)
        theta = math.remainder(theta + omega * DT, 2.0 * math.pi)
    return calls, reset_time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--presets", nargs="+", default=["report", "figure8"])
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}"
    )
    settings = MpcSettings()  # N = 30, T_m = 0.05 s, the default bounds and weights
    print(f"N = {settings.horizon}, T_m = {settings.step} s, eps = {settings.eps}")
    header = (
        f"{'preset':<10}{'calls':>7}{'median ms':>11}{'p95 ms':>9}{'max ms':>9}"
        f"{'osqp %':>8}{'iter/solve':>11}{'fallbacks':>10}{'reset ms':>10}{'s/run':>8}"
    )
    print(header)
    for preset in args.presets:
        scenario = stand_in(preset)
        controller = Mpc(settings)
        closed_loop(controller, scenario)  # warm: numba kernels loaded, OSQP imported
        times: list[float] = []
        resets = []
        solve = iters = solves = fallbacks = 0.0
        for _ in range(args.repeats):
            calls, reset_time = closed_loop(controller, scenario)
            times += calls
            resets.append(reset_time)
            solve += controller.stats["solve_time"]
            iters += controller.stats["iterations"]
            solves += controller.stats["solves"]
            fallbacks += controller.stats["fallbacks"]
        ms = 1e3 * np.array(times)
        print(
            f"{preset:<10}{ms.size:>7}{np.median(ms):>11.3f}{np.percentile(ms, 95):>9.3f}"
            f"{ms.max():>9.2f}{100.0 * solve / (ms.sum() / 1e3):>8.1f}{iters / solves:>11.1f}"
            f"{int(fallbacks):>10}{1e3 * np.median(resets):>10.2f}"
            f"{ms.sum() / 1e3 / args.repeats:>8.3f}"
        )
    # The terminal cost at a new twist: Newton–Kleinman from a neighbour against scipy's CARE.
    q, r = np.array(settings.q), np.array(settings.r)
    start = terminal_cost(0.5, 0.25, q, r)
    for label, fn in (
        ("Newton–Kleinman from a neighbour", lambda: terminal_cost(0.52, 0.27, q, r, start=start)),
        ("scipy solve_continuous_are", lambda: terminal_cost(0.52, 0.27, q, r)),
    ):
        fn()
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(20):
                fn()
            best = min(best, (time.perf_counter() - t0) / 20)
        print(f"terminal cost, {label}: {1e6 * best:.0f} µs")


if __name__ == "__main__":
    main()
