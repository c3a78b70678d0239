"""neurotrack.rng against NumPy: the same seeding, the same raw bits, doubles and normals.

NumPy is the oracle throughout: ``PCG64(SeedSequence(seed, spawn_key=key))`` for the states,
``Generator.random`` / ``standard_normal`` for the draws, compared bit for bit (as uint64 views).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numba import njit

from neurotrack import rng

EDGE_SEEDS = (0, 1, 2**32 - 1, 2**32, 2**62 - 1)
EDGE_KEYS = ((0, 0), (1, 1), (5, 4), (2**32 - 1, 2**32), (2**63 - 1, 0))


def _bit_generator(seed, key):
    return np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key))


def _generator(seed, key):
    return np.random.Generator(_bit_generator(seed, key))


def _states(seed, keys):
    states = np.zeros((len(keys), 4), dtype=np.uint64)
    rng.seed_streams(seed, np.array(keys, dtype=np.int64).reshape(-1, 2), states)
    return states


def _as_ints(row):
    """A states row as NumPy's PCG64 state dict holds it: (state, inc) as Python ints."""
    return (int(row[0]) << 64 | int(row[1]), int(row[2]) << 64 | int(row[3]))


def _numpy_state(bit_generator):
    state = bit_generator.state["state"]
    return (state["state"], state["inc"])


def _bits(values):
    return np.asarray(values, dtype=np.float64).view(np.uint64)


@njit
def _raw(states, i, n):
    out = np.empty(n, dtype=np.uint64)
    for j in range(n):
        out[j] = rng.next_uint64(states, i)
    return out


@njit
def _doubles(states, i, n):
    out = np.empty(n)
    for j in range(n):
        out[j] = rng.next_double(states, i)
    return out


@njit
def _normals(states, i, n):
    out = np.empty(n)
    for j in range(n):
        out[j] = rng.standard_normal(states, i)
    return out


@njit
def _interleaved(states, i, repeats):
    """The loop's order: 2 normals, then 4 doubles, ``repeats`` times; shape (repeats, 6)."""
    out = np.empty((repeats, 6))
    for j in range(repeats):
        for k in range(2):
            out[j, k] = rng.standard_normal(states, i)
        for k in range(4):
            out[j, 2 + k] = rng.next_double(states, i)
    return out


# ------------------------------------------------------------------------------- seeding


@pytest.mark.parametrize("seed", EDGE_SEEDS)
def test_seeding_reproduces_numpy_at_edge_seeds_and_keys(seed):
    states = _states(seed, EDGE_KEYS)
    for key, row in zip(EDGE_KEYS, states):
        assert _as_ints(row) == _numpy_state(_bit_generator(seed, key)), key


@given(
    seed=st.integers(0, 2**62 - 1),
    source=st.integers(0, 40),
    part=st.integers(0, 40),
)
def test_seeding_reproduces_numpy(seed, source, part):
    states = _states(seed, [(source, part)])
    assert _as_ints(states[0]) == _numpy_state(_bit_generator(seed, (source, part)))


@given(seed=st.integers(0, 2**63 - 1), key=st.tuples(*[st.integers(0, 2**63 - 1)] * 2))
def test_seeding_reproduces_numpy_over_the_int64_range(seed, key):
    states = _states(seed, [key])
    assert _as_ints(states[0]) == _numpy_state(_bit_generator(seed, key))


def test_every_row_is_seeded_from_its_own_key():
    keys = [(0, 0), (0, 1), (1, 0), (5, 4)]
    states = _states(12345, keys)
    assert len({_as_ints(row) for row in states}) == len(keys)


@pytest.mark.parametrize(("seed", "key"), [(-1, (0, 0)), (3, (-1, 0)), (3, (0, -2))])
def test_negative_seeds_and_keys_are_refused_like_numpy(seed, key):
    with pytest.raises(ValueError):
        np.random.SeedSequence(seed, spawn_key=key)
    with pytest.raises(ValueError):
        _states(seed, [key])


# ------------------------------------------------------------------------------- the draws


@given(seed=st.integers(0, 2**62 - 1), key=st.tuples(st.integers(0, 20), st.integers(0, 20)))
def test_raw_bits_are_pcg64s(seed, key):
    states = _states(seed, [key])
    bit_generator = _bit_generator(seed, key)
    np.testing.assert_array_equal(_raw(states, 0, 1000), bit_generator.random_raw(1000))
    assert _as_ints(states[0]) == _numpy_state(bit_generator)


@pytest.mark.parametrize(("seed", "key"), [(0, (0, 0)), (2**62 - 1, (5, 4))])
def test_doubles_are_generator_random_bit_for_bit(seed, key):
    states = _states(seed, [key])
    generator = _generator(seed, key)
    np.testing.assert_array_equal(_bits(_doubles(states, 0, 10**5)), _bits(generator.random(10**5)))
    assert _as_ints(states[0]) == _numpy_state(generator.bit_generator)


@pytest.mark.parametrize(("seed", "key"), [(7, (5, 4)), (2**32, (1, 1))])
def test_normals_are_generator_standard_normal_bit_for_bit(seed, key):
    n = 10**6
    states = _states(seed, [key])
    generator = _generator(seed, key)
    expected = generator.standard_normal(n)
    np.testing.assert_array_equal(_bits(_normals(states, 0, n)), _bits(expected))
    # The same raw draws consumed: the slow paths draw extra uniforms, which the final states
    # would show if they differed in number.
    assert _as_ints(states[0]) == _numpy_state(generator.bit_generator)
    # NumPy's own output reaches the tail (|x| > r only comes from layer 0's tail branch), so
    # the comparison above covered it.
    assert np.count_nonzero(np.abs(expected) > rng.ziggurat_nor_r) > 10
    # The wedges and the tail drew extra raw numbers, so they were taken.
    assert _as_ints(states[0]) != _numpy_state(_advanced(seed, key, n))


def _advanced(seed, key, n):
    bit_generator = _bit_generator(seed, key)
    bit_generator.advance(n)
    return bit_generator


def test_interleaved_draws_consume_numpys_raw_draws():
    seed, key, repeats = 2026, (1, 0), 50_000
    states = _states(seed, [key])
    generator = _generator(seed, key)
    expected = np.empty((repeats, 6))
    for j in range(repeats):
        expected[j, :2] = generator.standard_normal(2)
        expected[j, 2:] = generator.random(4)
    np.testing.assert_array_equal(_bits(_interleaved(states, 0, repeats)), _bits(expected))
    assert np.count_nonzero(np.abs(expected[:, :2]) > rng.ziggurat_nor_r) > 0


def test_streams_in_one_array_are_independent():
    keys = [(0, 0), (1, 1), (2, 0)]
    states = _states(99, keys)
    untouched = states[[0, 2]].copy()
    _normals(states, 1, 10_000)
    np.testing.assert_array_equal(states[[0, 2]], untouched)
    np.testing.assert_array_equal(
        _bits(_normals(states, 0, 1000)), _bits(_generator(99, (0, 0)).standard_normal(1000))
    )
    np.testing.assert_array_equal(
        _bits(_doubles(states, 2, 1000)), _bits(_generator(99, (2, 0)).random(1000))
    )


def test_ziggurat_tables_are_the_normal_ones():
    """numba's tables: layer edges x_i = wi_i·2**52, fi = exp(-x²/2), ki = 2**52·x_{i-1}/x_i.

    Built from the tables' own definitions (Marsaglia and Tsang's 256-layer ziggurat for the
    normal density), so the exponential or float32 tables, or a shifted copy, would fail.
    """
    wi, ki, fi = rng.wi_double, rng.ki_double, rng.fi_double
    assert (wi.dtype, ki.dtype, fi.dtype) == (np.float64, np.uint64, np.float64)
    assert wi.shape == ki.shape == fi.shape == (256,)
    x = wi * 2.0**52
    assert x[255] == pytest.approx(rng.ziggurat_nor_r, rel=1e-15)
    assert rng.ziggurat_nor_r == pytest.approx(3.6541528853610088, rel=1e-15)
    assert rng.ziggurat_nor_inv_r == pytest.approx(1.0 / rng.ziggurat_nor_r, rel=1e-15)
    np.testing.assert_allclose(fi[1:], np.exp(-0.5 * x[1:] ** 2), rtol=1e-15, atol=0)
    assert fi[0] == 1.0
    assert ki[1] == 0
    np.testing.assert_allclose(ki[2:], np.floor(2.0**52 * x[1:-1] / x[2:]), rtol=0, atol=1)
    assert ki[0] == pytest.approx(2.0**52 * rng.ziggurat_nor_r / x[0], rel=1e-15)
    # Equal layer areas: each layer's rectangle x_i·(f(x_{i-1}) - f(x_i)) is the same v.
    areas = x[2:] * (fi[1:-1] - fi[2:])
    np.testing.assert_allclose(areas, areas[0], rtol=1e-9)
