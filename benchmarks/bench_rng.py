"""NumPy's random streams in compiled code: neurotrack.rng against numba's Generator methods.

Run:  python benchmarks/bench_rng.py [--draws N] [--seeds M]

Prints ns per draw of ``standard_normal`` and of a uniform double (``next_double`` /
``Generator.random()``) in a compiled loop, ours (a PCG64 state row of a uint64 array) against
numba's own ``np.random.Generator`` methods (a NumPy Generator handed to the compiled function);
and the cost of seeding a run's 12 streams: ``seed_streams`` in a compiled loop against
``neurotrack.sensors.noise_generators`` (12 NumPy Generators made in Python). Each figure is
the best of several repeats on warm kernels. Both sides draw the same numbers (checked first).
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np
from bench_core import best, cpu_model
from numba import njit

from neurotrack import rng
from neurotrack.sensors import STREAMS, noise_generators


@njit(cache=True)
def ours_normal(states, n):
    total = 0.0
    for _ in range(n):
        total += rng.standard_normal(states, 0)
    return total


@njit(cache=True)
def ours_double(states, n):
    total = 0.0
    for _ in range(n):
        total += rng.next_double(states, 0)
    return total


@njit
def numba_normal(generator, n):
    total = 0.0
    for _ in range(n):
        total += generator.standard_normal()
    return total


@njit
def numba_double(generator, n):
    total = 0.0
    for _ in range(n):
        total += generator.random()
    return total


@njit(cache=True)
def seed_many(first_seed, n_seeds, keys, states):
    for seed in range(first_seed, first_seed + n_seeds):
        rng.seed_streams(seed, keys, states)


def fresh_states(seed: int) -> np.ndarray:
    states = np.zeros((len(STREAMS), 4), dtype=np.uint64)
    rng.seed_streams(seed, STREAMS, states)
    return states


def check_same_numbers(seed: int) -> None:
    """Our seeding is noise_generators', and both draw loops sum the same numbers."""
    generators = noise_generators(seed)
    states = fresh_states(seed)
    for row, generator in zip(states, generators, strict=True):
        held = generator.bit_generator.state["state"]
        assert (int(row[0]) << 64 | int(row[1]), int(row[2]) << 64 | int(row[3])) == (
            held["state"],
            held["inc"],
        )
    assert ours_normal(states, 10_000) == numba_normal(generators[0], 10_000)
    assert ours_double(states, 10_000) == numba_double(generators[0], 10_000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=10_000_000)
    parser.add_argument("--seeds", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} cores, {platform.machine()}; "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )
    check_same_numbers(2026)
    n, r = args.draws, args.repeats
    rows = []
    for name, ours, theirs in (
        ("standard_normal", ours_normal, numba_normal),
        ("double in [0, 1)", ours_double, numba_double),
    ):
        states = fresh_states(1)
        generator = noise_generators(1)[0]
        t_ours = best(lambda ours=ours, states=states: ours(states, n), r) / n
        t_numba = best(lambda theirs=theirs, g=generator: theirs(g, n), r) / n
        rows.append((f"{name}, ns a draw", t_ours * 1e9, t_numba * 1e9, "numba Generator"))

    states = fresh_states(0)
    seed_many(0, 10, STREAMS, states)
    m = args.seeds
    t_seed = best(lambda: seed_many(0, m, STREAMS, states), r) / m
    m_py = max(m // 100, 100)
    t_py = best(lambda: [noise_generators(s) for s in range(m_py)], r) / m_py
    rows.append(("seeding 12 streams, µs a run", t_seed * 1e6, t_py * 1e6, "noise_generators"))

    print(f"{'':<32}{'ours':>10}{'other':>10}  {'ratio':>7}  other is")
    for label, a, b, other in rows:
        print(f"{label:<32}{a:>10.3g}{b:>10.3g}  {b / a:>6.1f}×  {other}")


if __name__ == "__main__":
    main()
