"""``neurotrack.elementary`` against the C library (Python's ``math``), in ulp.

The oracle is ``math``'s libm, not NumPy: NumPy's ``sin``/``cos`` may be its own SIMD
implementations.  The distance between two doubles is counted in representable doubles
between them (their IEEE 754 bit patterns, ordered), so a bound of 1 means "the same or a
neighbour".
"""

from __future__ import annotations

import math
import platform
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numba import njit

from neurotrack import elementary as el

SIN_COS_ULP = 1
EXP_ULP = 1
ATAN2_ULP = 2
EXP_MAX = 709.782712893384  # the largest x with a finite e^x
EXP_MIN = -745.1332191019411  # the smallest x with a non-zero e^x


def _ordinal(values) -> np.ndarray:
    """Each double's place in the ordered doubles (-0 and +0 share 0)."""
    bits = np.asarray(values, dtype=np.float64).view(np.int64)
    return np.where(bits < 0, np.int64(-0x8000000000000000) - bits, bits)


def ulp_distance(a, b) -> np.ndarray:
    """How many representable doubles lie between ``a`` and ``b`` (elementwise)."""
    return np.abs(_ordinal(a) - _ordinal(b))


@njit
def _sincos_all(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = el.sincos(x[i])
    return s, c


@njit
def _sin_cos_separately(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i] = el.sin(x[i])
        c[i] = el.cos(x[i])
    return s, c


@njit
def _exp_all(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = el.exp(x[i])
    return out


@njit
def _atan2_all(y, x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = el.atan2(y[i], x[i])
    return out


def _libm(fn, *columns) -> np.ndarray:
    return np.array([fn(*args) for args in zip(*columns, strict=True)], dtype=np.float64)


def _assert_sincos_close(x: np.ndarray) -> None:
    s, c = _sincos_all(x)
    worst_s = ulp_distance(s, _libm(math.sin, x))
    worst_c = ulp_distance(c, _libm(math.cos, x))
    assert worst_s.max() <= SIN_COS_ULP, (x[worst_s.argmax()], worst_s.max())
    assert worst_c.max() <= SIN_COS_ULP, (x[worst_c.argmax()], worst_c.max())


# --- sin and cos ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "half_width", [math.pi / 4, 2 * math.pi, 100.0, 1e4, el.REDUCE_LIMIT], ids=str
)
def test_sincos_within_one_ulp_over_the_range(half_width):
    x = np.random.default_rng(7).uniform(-half_width, half_width, 200_000)
    _assert_sincos_close(x)


def test_sincos_near_the_multiples_of_half_pi():
    # sin or cos is tiny there, and all of its bits come from the reduction's low parts.
    k = np.arange(-300_000, 300_001, dtype=np.float64)
    x = k * (math.pi / 2)
    x = x[np.abs(x) < el.REDUCE_LIMIT]
    near = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    _assert_sincos_close(near)


def test_sincos_at_the_edges():
    tiny = [5e-324, 2.2250738585072014e-308, 1e-300, 1e-20, 2.0**-27, 1e-8]
    edges = [0.0, math.pi, math.pi / 2, math.pi / 4, 3 * math.pi / 4, 1.0, 10.0]
    big = [np.nextafter(el.REDUCE_LIMIT, 0.0), 1e6, 123456.789]
    values = np.array(tiny + edges + big, dtype=np.float64)
    _assert_sincos_close(np.concatenate([values, -values]))


def test_sin_keeps_the_sign_of_zero_and_subnormals_exactly():
    x = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310])
    s, c = _sincos_all(x)
    assert np.array_equal(s.view(np.int64), x.view(np.int64))
    assert np.all(c == 1.0)


def test_sincos_is_nan_beyond_its_range_and_for_inf_and_nan():
    x = np.array([el.REDUCE_LIMIT, -el.REDUCE_LIMIT, 2e6, 1e300, math.inf, -math.inf, math.nan])
    s, c = _sincos_all(x)
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


def test_sin_and_cos_are_sincos_halves():
    x = np.random.default_rng(3).uniform(-50.0, 50.0, 10_000)
    s, c = _sincos_all(x)
    s1, c1 = _sin_cos_separately(x)
    assert np.array_equal(s, s1) and np.array_equal(c, c1)


@given(st.floats(min_value=-el.REDUCE_LIMIT, max_value=el.REDUCE_LIMIT, exclude_max=True))
def test_sincos_within_one_ulp_for_any_argument(x):
    s, c = el.sincos(x)
    assert ulp_distance(s, math.sin(x)) <= SIN_COS_ULP
    assert ulp_distance(c, math.cos(x)) <= SIN_COS_ULP


# --- exp ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "low, high",
    [(-1.0, 1.0), (-50.0, 50.0), (EXP_MIN, EXP_MAX), (EXP_MIN, -708.4)],
    ids=["unit", "moderate", "whole range", "subnormal results"],
)
def test_exp_within_one_ulp(low, high):
    x = np.random.default_rng(11).uniform(low, high, 200_000)
    worst = ulp_distance(_exp_all(x), _libm(math.exp, x))
    assert worst.max() <= EXP_ULP, (x[worst.argmax()], worst.max())


def test_exp_at_the_edges():
    x = np.array([0.0, -0.0, 1e-300, -1e-300, 2.0**-30, EXP_MAX, EXP_MIN, -708.3964185322641, 1.0])
    worst = ulp_distance(_exp_all(x), _libm(math.exp, x))
    assert worst.max() <= EXP_ULP
    assert el.exp(0.0) == 1.0


def test_exp_overflows_and_underflows_like_libm():
    high = np.array([np.nextafter(EXP_MAX, math.inf), 710.0, 1e4, 1e300, math.inf])
    low = np.array([np.nextafter(EXP_MIN, -math.inf), -746.0, -1e4, -1e300, -math.inf])
    assert np.all(_exp_all(high) == math.inf)
    assert np.all(_exp_all(low) == 0.0)
    assert math.isnan(el.exp(math.nan))


@given(st.floats(min_value=EXP_MIN, max_value=EXP_MAX))
def test_exp_within_one_ulp_for_any_argument(x):
    assert ulp_distance(el.exp(x), math.exp(x)) <= EXP_ULP


# --- atan2 ----------------------------------------------------------------------------------


def test_atan2_within_two_ulp_over_magnitudes_and_quadrants():
    rng = np.random.default_rng(5)
    n = 300_000
    y = rng.standard_normal(n) * np.exp(rng.uniform(-30.0, 30.0, n))
    x = rng.standard_normal(n) * np.exp(rng.uniform(-30.0, 30.0, n))
    worst = ulp_distance(_atan2_all(y, x), _libm(math.atan2, y, x))
    assert worst.max() <= ATAN2_ULP, (y[worst.argmax()], x[worst.argmax()], worst.max())


def test_atan2_across_each_interval_boundary():
    # Ratios on both sides of s_atan.c's interval ends 7/16 and 11/16, and of 1 and their
    # reciprocals, in all four quadrants.
    ends = np.array([0.4375, 0.6875, 1.0, 1 / 0.4375, 1 / 0.6875])
    ratios = np.concatenate([ends, np.nextafter(ends, 0.0), np.nextafter(ends, 2.0)])
    y = np.concatenate([ratios, -ratios, ratios, -ratios])
    x = np.concatenate([np.ones(ratios.size), np.ones(ratios.size), -np.ones(2 * ratios.size)])
    worst = ulp_distance(_atan2_all(y, x), _libm(math.atan2, y, x))
    assert worst.max() <= ATAN2_ULP


def test_atan2_special_values_are_ieee_754s():
    values = [0.0, -0.0, 5e-324, -5e-324, 1.0, -1.0, 1e308, -1e308, math.inf, -math.inf]
    y, x = (np.array(v) for v in zip(*[(a, b) for a in values for b in values], strict=True))
    ours = _atan2_all(y, x)
    theirs = _libm(math.atan2, y, x)
    exact = (y == 0.0) | (x == 0.0) | np.isinf(y) | np.isinf(x)
    assert np.array_equal(ours[exact].view(np.int64), theirs[exact].view(np.int64))
    assert ulp_distance(ours, theirs).max() <= ATAN2_ULP
    assert math.isnan(el.atan2(math.nan, 1.0)) and math.isnan(el.atan2(1.0, math.nan))


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(finite, finite)
def test_atan2_within_two_ulp_for_any_arguments(y, x):
    assert ulp_distance(el.atan2(y, x), math.atan2(y, x)) <= ATAN2_ULP


# --- vectorisable -----------------------------------------------------------------------------


@njit
def _sum_of_sincos(x, out):
    for i in range(x.size):
        s, c = el.sincos(x[i])
        out[i] = s + c


@njit
def _exps(x, out):
    for i in range(x.size):
        out[i] = el.exp(x[i])


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 mnemonics")
@pytest.mark.parametrize("kernel", [_sum_of_sincos, _exps], ids=lambda k: k.__name__)
def test_a_loop_over_them_vectorises(kernel):
    # LLVM's loop vectoriser gives up on a loop body with a branch it cannot turn into
    # selects or a call it has no vector form of: packed multiplies (mulpd, SSE2 or AVX)
    # in the loop's machine code mean that it vectorised.  (A loop over atan2 does not
    # vectorise, branch-free as its source is: see the module's docstring.)
    x = np.linspace(-3.0, 3.0, 64)
    out = np.empty_like(x)
    kernel(x, out)
    (assembly,) = kernel.inspect_asm().values()
    assert re.search(r"\bv?mulpd\b", assembly)
