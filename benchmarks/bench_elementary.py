"""neurotrack.elementary against the C library: ns a call, independent and dependent arguments.

Run:  python benchmarks/bench_elementary.py [--calls N] [--repeats R]

Two figures a function, ns a call, each the best of R repeats on warm kernels:

- *independent*: a loop over an array of arguments writing an array of results, which the
  out-of-order core overlaps and LLVM may vectorise: what a loop over robots in lanes sees;
- *dependent*: each argument computed from the last result, so that a call waits for the
  one before: what a robot's own step, a chain of dependent operations, sees.

"ours" is ``neurotrack.elementary``, "libm" is ``math`` in the same compiled loop (numba calls
the C library).  ``sincos`` is timed as sin and cos of the same argument on both sides.
"""

from __future__ import annotations

import argparse
import math
import os
import platform

import numpy as np
from bench_core import best, cpu_model
from numba import njit

from neurotrack import elementary as el


@njit(cache=True)
def ours_sincos_independent(x, out):
    for i in range(x.size):
        s, c = el.sincos(x[i])
        out[i] = s + c


@njit(cache=True)
def libm_sincos_independent(x, out):
    for i in range(x.size):
        out[i] = math.sin(x[i]) + math.cos(x[i])


@njit(cache=True)
def ours_exp_independent(x, out):
    for i in range(x.size):
        out[i] = el.exp(x[i])


@njit(cache=True)
def libm_exp_independent(x, out):
    for i in range(x.size):
        out[i] = math.exp(x[i])


@njit(cache=True)
def ours_atan2_independent(x, out):
    for i in range(x.size - 1):
        out[i] = el.atan2(x[i], x[i + 1])


@njit(cache=True)
def libm_atan2_independent(x, out):
    for i in range(x.size - 1):
        out[i] = math.atan2(x[i], x[i + 1])


@njit(cache=True)
def ours_sincos_dependent(n, x):
    for _ in range(n):
        s, c = el.sincos(x)
        x = s + c + 0.5
    return x


@njit(cache=True)
def libm_sincos_dependent(n, x):
    for _ in range(n):
        x = math.sin(x) + math.cos(x) + 0.5
    return x


@njit(cache=True)
def ours_exp_dependent(n, x):
    for _ in range(n):
        x = el.exp(-x) + 0.3
    return x


@njit(cache=True)
def libm_exp_dependent(n, x):
    for _ in range(n):
        x = math.exp(-x) + 0.3
    return x


@njit(cache=True)
def ours_atan2_dependent(n, x):
    for _ in range(n):
        x = el.atan2(x, 0.7) + 0.3
    return x


@njit(cache=True)
def libm_atan2_dependent(n, x):
    for _ in range(n):
        x = math.atan2(x, 0.7) + 0.3
    return x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=4_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )
    n, r = args.calls, args.repeats
    x = np.random.default_rng(0).uniform(-10.0, 10.0, n)
    out = np.empty_like(x)
    cases = [
        ("sincos", ours_sincos_independent, libm_sincos_independent),
        ("exp", ours_exp_independent, libm_exp_independent),
        ("atan2", ours_atan2_independent, libm_atan2_independent),
    ]
    chains = {
        "sincos": (ours_sincos_dependent, libm_sincos_dependent),
        "exp": (ours_exp_dependent, libm_exp_dependent),
        "atan2": (ours_atan2_dependent, libm_atan2_dependent),
    }
    header = f"{'ns a call':<12}{'independent: ours':>19}{'libm':>8}"
    print(header + f"{'dependent: ours':>18}{'libm':>8}")
    for name, ours, libm in cases:
        ours(x[:8], out[:8])
        libm(x[:8], out[:8])
        t_ours = best(lambda f=ours: f(x, out), r) / n * 1e9
        t_libm = best(lambda f=libm: f(x, out), r) / n * 1e9
        ours_chain, libm_chain = chains[name]
        ours_chain(8, 0.1)
        libm_chain(8, 0.1)
        c_ours = best(lambda f=ours_chain: f(n, 0.1), r) / n * 1e9
        c_libm = best(lambda f=libm_chain: f(n, 0.1), r) / n * 1e9
        print(f"{name:<12}{t_ours:>19.3g}{t_libm:>8.3g}{c_ours:>18.3g}{c_libm:>8.3g}")


if __name__ == "__main__":
    main()
