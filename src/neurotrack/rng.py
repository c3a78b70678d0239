"""NumPy's random streams, seeded and drawn inside compiled code.

A stream is one row of a ``uint64`` array ``states`` of shape (S, 4), holding a PCG64 state as
``[state_hi, state_lo, inc_hi, inc_lo]`` (the 128-bit LCG state and increment, high 64 bits
first, the order of NumPy's ``pcg64_get_state``). :func:`seed_streams` fills the rows from an
integer seed and (source, part) spawn keys exactly as
``np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(source, part)))`` does, and the draw
functions advance one row in place and return NumPy ``Generator``'s numbers bit for bit:
:func:`next_uint64` (``PCG64.random_raw``), :func:`next_double` (``Generator.random``) and
:func:`standard_normal` (``Generator.standard_normal``). A run's streams thus cost no Python
object, and a seed means the same noise as the ``Generator`` objects of
``neurotrack.sensors.noise_generators``.

The algorithms are NumPy's (``numpy/random/bit_generator.pyx``: ``SeedSequence``;
``numpy/random/src/pcg64/pcg64.h``: PCG64 "XSL-RR 128/64"; ``numpy/random/src/distributions/
distributions.c``: ``random_standard_normal``). numba has no 128-bit integer, so the LCG's
multiply-add is done on 64-bit halves, and SeedSequence's 32-bit arithmetic on ``uint64``
values masked to 32 bits. Every operand is typed ``np.uint64``: in numba, mixing ``uint64`` with
``int64`` promotes to ``float64``.

The ziggurat tables (``wi_double``, ``ki_double``, ``fi_double``) and its constants are those
numba ships in ``numba.np.random._constants`` for its own ``Generator.standard_normal``, copied
from NumPy's ``numpy/random/src/distributions/ziggurat_constants.h``.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.np.random._constants import (
    fi_double,
    ki_double,
    wi_double,
    ziggurat_nor_inv_r,
    ziggurat_nor_r,
)

_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U8 = np.uint64(8)
_U11 = np.uint64(11)
_U16 = np.uint64(16)
_U32 = np.uint64(32)
_U58 = np.uint64(58)
_U63 = np.uint64(63)
_U64 = np.uint64(64)
_MASK32 = np.uint64(0xFFFFFFFF)
_MASK52 = np.uint64(0x000FFFFFFFFFFFFF)
_BYTE = np.uint64(0xFF)

# SeedSequence's hash constants (numpy/random/bit_generator.pyx).
_INIT_A = np.uint64(0x43B0D7E5)
_MULT_A = np.uint64(0x931E8875)
_INIT_B = np.uint64(0x8B51F9DD)
_MULT_B = np.uint64(0x58F38DED)
_MIX_MULT_L = np.uint64(0xCA01F9DD)
_MIX_MULT_R = np.uint64(0x4973F715)
_POOL_SIZE = 4

# PCG_DEFAULT_MULTIPLIER_128 (numpy/random/src/pcg64/pcg64.h), high and low 64 bits.
_MULT_HI = np.uint64(2549297995355413924)
_MULT_LO = np.uint64(4865540595714422341)

_TWO_POW_M53 = 1.0 / 9007199254740992.0
_TWO_POW_32 = 1 << 32


# --------------------------------------------------------------- SeedSequence (32-bit words)


@njit(cache=True, forceinline=False)
def _hashmix(value, hash_const):
    """SeedSequence's ``hashmix``: the hashed word and the advanced hash constant.

    Parameters
    ----------
    value, hash_const : uint64
        32-bit words (high bits zero).

    Returns
    -------
    (uint64, uint64)
        The hashed word and the new hash constant, both 32-bit.
    """
    value = (value ^ hash_const) & _MASK32
    hash_const = (hash_const * _MULT_A) & _MASK32
    value = (value * hash_const) & _MASK32
    return value ^ (value >> _U16), hash_const


@njit(cache=True, forceinline=False)
def _mix(x, y):
    """SeedSequence's ``mix`` of two 32-bit words (``uint64`` holding 32 bits)."""
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK32
    return result ^ (result >> _U16)


@njit(cache=True, forceinline=False)
def _mix_word(pool, word, hash_const):
    """Mix one entropy word past the pool's size into every pool word (``mix_entropy``'s tail).

    Returns
    -------
    uint64
        The advanced hash constant.
    """
    for i_dst in range(_POOL_SIZE):
        hashed, hash_const = _hashmix(word, hash_const)
        pool[i_dst] = _mix(pool[i_dst], hashed)
    return hash_const


@njit(cache=True, forceinline=False)
def _mix_int(pool, value, hash_const):
    """Mix a non-negative int64 into the pool as ``_coerce_to_uint32_array`` splits it.

    The value becomes its 32-bit words, lowest first: one word when below 2**32 (0 included),
    else two.

    Returns
    -------
    uint64
        The advanced hash constant.
    """
    word = np.uint64(value)
    hash_const = _mix_word(pool, word & _MASK32, hash_const)
    if value >= _TWO_POW_32:
        hash_const = _mix_word(pool, word >> _U32, hash_const)
    return hash_const


@njit(cache=True, forceinline=False)
def _seed_pool(seed, source, part, pool):
    """The entropy pool of ``SeedSequence(seed, spawn_key=(source, part))``.

    Reproduces ``SeedSequence.get_assembled_entropy`` and ``mix_entropy``: the seed's 32-bit
    words (one below 2**32, else two) padded with zeros to the pool size (NumPy pads when a
    spawn key is given), then the key's words; the first four are hashed into the pool and
    mixed across it, each later word is mixed into every pool word.

    Parameters
    ----------
    seed, source, part : int
        Non-negative, below 2**63.
    pool : ndarray of uint64, shape (4,)
        Receives the pool's four 32-bit words.
    """
    word = np.uint64(seed)
    hash_const = _INIT_A
    for i in range(_POOL_SIZE):
        entropy = _U0
        if i == 0:
            entropy = word & _MASK32
        elif i == 1:
            entropy = word >> _U32
        pool[i], hash_const = _hashmix(entropy, hash_const)
    for i_src in range(_POOL_SIZE):
        for i_dst in range(_POOL_SIZE):
            if i_src != i_dst:
                hashed, hash_const = _hashmix(pool[i_src], hash_const)
                pool[i_dst] = _mix(pool[i_dst], hashed)
    hash_const = _mix_int(pool, source, hash_const)
    _mix_int(pool, part, hash_const)


@njit(cache=True, forceinline=False)
def _generate_state(pool, out):
    """``SeedSequence.generate_state(len(out), np.uint64)`` from the pool.

    Parameters
    ----------
    pool : ndarray of uint64, shape (4,)
        The pool's 32-bit words.
    out : ndarray of uint64, shape (n,)
        Receives the n 64-bit words (each two 32-bit words, low first).
    """
    hash_const = _INIT_B
    for i in range(out.shape[0]):
        words = _U0
        for half in range(2):
            data = pool[(2 * i + half) % _POOL_SIZE] ^ hash_const
            hash_const = (hash_const * _MULT_B) & _MASK32
            data = (data * hash_const) & _MASK32
            data ^= data >> _U16
            words |= data << (_U32 * np.uint64(half))
        out[i] = words


# --------------------------------------------------------------- PCG64 (128-bit LCG halves)


@njit(cache=True, forceinline=False)
def _mul64(x, y):
    """The full 128-bit product of two uint64, as (high, low) (pcg64.h's ``_pcg_mult64``)."""
    x0, x1 = x & _MASK32, x >> _U32
    y0, y1 = y & _MASK32, y >> _U32
    w0 = x0 * y0
    t = x1 * y0 + (w0 >> _U32)
    w1 = (t & _MASK32) + x0 * y1
    return x1 * y1 + (t >> _U32) + (w1 >> _U32), x * y


@njit(cache=True, forceinline=False)
def _lcg_step(state_hi, state_lo, inc_hi, inc_lo):
    """One PCG64 step, state * PCG_DEFAULT_MULTIPLIER_128 + inc mod 2**128, as (high, low)."""
    hi, lo = _mul64(state_lo, _MULT_LO)
    hi += state_hi * _MULT_LO + state_lo * _MULT_HI
    lo += inc_lo
    carry = _U1 if lo < inc_lo else _U0
    return hi + inc_hi + carry, lo


@njit(cache=True, forceinline=False)
def _pcg64_seed(seed_words, row):
    """PCG64's seeding from ``generate_state(4, np.uint64)`` (``pcg_setseq_128_srandom_r``).

    initstate = seed_words[0:2], initseq = seed_words[2:4] (high word first); state = 0,
    inc = (initseq << 1) | 1, step, state += initstate, step.

    Parameters
    ----------
    seed_words : ndarray of uint64, shape (4,)
    row : ndarray of uint64, shape (4,)
        Receives [state_hi, state_lo, inc_hi, inc_lo].
    """
    inc_hi = (seed_words[2] << _U1) | (seed_words[3] >> _U63)
    inc_lo = (seed_words[3] << _U1) | _U1
    hi, lo = _lcg_step(_U0, _U0, inc_hi, inc_lo)
    lo += seed_words[1]
    carry = _U1 if lo < seed_words[1] else _U0
    hi += seed_words[0] + carry
    hi, lo = _lcg_step(hi, lo, inc_hi, inc_lo)
    row[0], row[1], row[2], row[3] = hi, lo, inc_hi, inc_lo


@njit(cache=True, forceinline=False)
def seed_streams(seed, keys, states):
    """Seed one PCG64 stream per spawn key from one integer seed.

    Row s of ``states`` becomes the state of
    ``np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(keys[s, 0], keys[s, 1])))``.

    Parameters
    ----------
    seed : int
        The run's seed, 0 <= seed < 2**63 (NumPy accepts larger; this takes an int64).
    keys : ndarray of int64, shape (S, 2)
        The (source, part) spawn key of each stream, each >= 0.
    states : ndarray of uint64, shape (S, 4)
        Receives each stream's [state_hi, state_lo, inc_hi, inc_lo].

    Raises
    ------
    ValueError
        A negative seed or key (NumPy refuses them too).
    """
    if seed < 0:
        raise ValueError("seed must be non-negative")
    pool = np.empty(_POOL_SIZE, dtype=np.uint64)
    seed_words = np.empty(4, dtype=np.uint64)
    for s in range(keys.shape[0]):
        if keys[s, 0] < 0 or keys[s, 1] < 0:
            raise ValueError("spawn keys must be non-negative")
        _seed_pool(seed, keys[s, 0], keys[s, 1], pool)
        _generate_state(pool, seed_words)
        _pcg64_seed(seed_words, states[s])


# ------------------------------------------------------------------------------- the draws
#
# Inlined into the caller (forceinline: LLVM inlines them): as a call, a draw pays for handing
# ``states`` across the boundary (a reference-count round trip, and the call itself), which
# measured about as much as the ziggurat; inlined, a normal costs what numba's own Generator
# method does (benchmarks/bench_rng.py). A caller's numba cache then holds a copy of them:
# after editing this module, delete the caches (the caller's file did not change, so numba
# reuses them).
#
# Each has one signature: the loop names its streams by constants, which numba would type as
# literals and compile one copy of each draw for each stream (nine of next_uint64); LLVM
# folds the stream's constant into each inlined copy all the same.


@njit("uint64(uint64[:, ::1], int64)", cache=True, forceinline=True)
def next_uint64(states, i):
    """The next 64 random bits of stream i (``PCG64.random_raw``): step, then XSL-RR output.

    Parameters
    ----------
    states : ndarray of uint64, shape (S, 4)
        The streams; row i is advanced in place.
    i : int
        The stream.

    Returns
    -------
    uint64
    """
    hi, lo = _lcg_step(states[i, 0], states[i, 1], states[i, 2], states[i, 3])
    states[i, 0] = hi
    states[i, 1] = lo
    value = hi ^ lo
    rot = hi >> _U58
    return (value >> rot) | (value << ((_U64 - rot) & _U63))


@njit("float64(uint64[:, ::1], int64)", cache=True, forceinline=True)
def next_double(states, i):
    """A uniform draw in [0, 1) from stream i (``Generator.random``: ``(u >> 11) * 2**-53``).

    Parameters
    ----------
    states : ndarray of uint64, shape (S, 4)
        The streams; row i is advanced in place.
    i : int
        The stream.

    Returns
    -------
    float
    """
    return float(next_uint64(states, i) >> _U11) * _TWO_POW_M53


@njit("float64(uint64[:, ::1], int64, uint64)", cache=True, forceinline=True)
def _normal_tail(states, i, negative):
    """The ziggurat's tail beyond r (idx 0): Marsaglia's exponential rejection.

    1 - U rather than U keeps the logarithm finite (NumPy's ``log1p(-next_double)``).
    """
    while True:
        xx = -ziggurat_nor_inv_r * np.log1p(-next_double(states, i))
        yy = -np.log1p(-next_double(states, i))
        if yy + yy > xx * xx:
            return -(ziggurat_nor_r + xx) if negative else ziggurat_nor_r + xx


@njit("float64(uint64[:, ::1], int64)", cache=True, forceinline=True)
def standard_normal(states, i):
    """A standard normal draw from stream i (``Generator.standard_normal``).

    NumPy's ``random_standard_normal``: 256-layer ziggurat on one 64-bit draw (8 bits of
    layer, 1 of sign, 52 of magnitude); the fast path returns about 99.3 % of the time; layer
    0 falls to the tail (:func:`_normal_tail`), the others to a wedge test against exp(-x²/2)
    with one more uniform; a rejection starts over. Consumes exactly NumPy's raw draws.

    Parameters
    ----------
    states : ndarray of uint64, shape (S, 4)
        The streams; row i is advanced in place.
    i : int
        The stream.

    Returns
    -------
    float
    """
    while True:
        r = next_uint64(states, i)
        idx = r & _BYTE
        r >>= _U8
        rabs = (r >> _U1) & _MASK52
        x = float(rabs) * wi_double[idx]
        if r & _U1:
            x = -x
        if rabs < ki_double[idx]:
            return x
        if idx == _U0:
            return _normal_tail(states, i, (rabs >> _U8) & _U1)
        uniform = next_double(states, i)
        if (fi_double[idx - _U1] - fi_double[idx]) * uniform + fi_double[idx] < np.exp(
            -0.5 * x * x
        ):
            return x
