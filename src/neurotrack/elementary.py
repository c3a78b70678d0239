"""sin, cos, exp and atan2 without branches (fdlibm's algorithms), for loops over lanes.

These are the elementary functions that issue 16 asks for, for a batch that advances several
robots in the lanes of one vector: plain arithmetic, small enough for LLVM to inline into its
callers, with the cases chosen by selects instead of branches.  LLVM vectorises a loop over
:func:`sincos` or :func:`exp` (``tests/test_elementary.py`` looks for packed multiplies in its
machine code).  It does not vectorise a loop over :func:`atan2` unless ``x`` is a
compile-time constant, although it has no branch either; why was not found.

**The closed loop does not use them yet**, and should not until it runs robots in lanes.
A robot's step is a chain of dependent operations, so what counts there is each call's
latency, and the C library's FMA-tuned versions are quicker: in a chain of dependent calls
``sincos`` takes 23-24 ns here against 18-19, ``exp`` 26 against 11, ``atan2`` 31 against 27
(``benchmarks/bench_elementary.py``, 2-core Xeon @ 2.00 GHz).  Wired into every kernel, they
made the report loop 17-22 % slower (1.19 x 10^6 against 1.44-1.52 x 10^6 steps/s,
alternating runs), and changed every result at about 1e-13.  Over independent arguments,
as lanes would call them, the vectorised ``sincos`` takes 4.3-4.6 ns a call against the C
library's 21 ns, and ``exp`` 3.0 against 5.6 (``benchmarks/README.md``, "Elementary
functions").

Accuracy, as ``tests/test_elementary.py`` measures it against the C library (``math``):

- :func:`sincos`, :func:`sin`, :func:`cos`: within 1 ulp for ``|x| < REDUCE_LIMIT``
  (about 1.6 x 10^6 rad, some 260 000 turns), including the doubles nearest the multiples
  of pi/2, where the result is tiny; NaN beyond that, so that a caller sees an angle it
  cannot reduce accurately instead of going on with a wrong sine.
- :func:`exp`: within 1 ulp over the whole double range, subnormal results included;
  ``exp(x)`` is +inf above about 709.78 and 0 below about -745.13, like the C library's.
- :func:`atan2`: within 2 ulp everywhere, with IEEE 754's values for signed zeros and
  infinities.

The polynomials and constants are fdlibm's (``k_sin.c``, ``k_cos.c``, ``e_rem_pio2.c``,
``e_exp.c``, ``s_atan.c``, ``e_atan2.c``), which carry this notice::

    Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.

    Developed at SunPro, a Sun Microsystems, Inc. business.
    Permission to use, copy, modify, and distribute this
    software is freely granted, provided that this notice
    is preserved.

What differs from fdlibm is the branching: the reduction by pi/2 always takes all three of
its Cody-Waite steps (fdlibm stops when it has enough bits), the quadrant and atan's interval
are chosen with selects, out-of-range arguments of sin and cos become NaN by a select instead
of a call to a slower reduction, and exp scales by 2^k in two exact halves instead of calling
``scalbn``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.core.extending import intrinsic

__all__ = ["REDUCE_LIMIT", "atan2", "cos", "exp", "sin", "sincos"]

# Adding and subtracting 1.5 * 2^52 rounds a double of magnitude below 2^51 to the nearest
# whole number (ties to even), without a branch or a call.
_TO_WHOLE = 6755399441055744.0

# pi/2 in three 33-bit parts and the last one's tail (e_rem_pio2.c): n * PIO2_k is exact for
# |n| <= 2^20, so the reduction loses nothing up to REDUCE_LIMIT.
_INVPIO2 = 6.36619772367581382433e-01  # 0x3FE45F30, 0x6DC9C883
_PIO2_1 = 1.57079632673412561417e00  # 0x3FF921FB, 0x54400000
_PIO2_2 = 6.07710050630396597660e-11  # 0x3DD0B461, 0x1A600000
_PIO2_3 = 2.02226624871116645580e-21  # 0x3BA3198A, 0x2E000000
_PIO2_3T = 8.47842766036889956997e-32  # 0x397B839A, 0x252049C1

#: Largest ``|x|`` (rad) that :func:`sincos` reduces itself, 2^20 * pi/2 rounded down.
REDUCE_LIMIT = 1647099.0

# __kernel_sin and __kernel_cos on [-pi/4, pi/4] (k_sin.c, k_cos.c).
_S1 = -1.66666666666666324348e-01  # 0xBFC55555, 0x55555549
_S2 = 8.33333333332248946124e-03  # 0x3F811111, 0x1110F8A6
_S3 = -1.98412698298579493134e-04  # 0xBF2A01A0, 0x19C161D5
_S4 = 2.75573137070700676789e-06  # 0x3EC71DE3, 0x57B1FE7D
_S5 = -2.50507602534068634195e-08  # 0xBE5AE5E6, 0x8A2B9CEB
_S6 = 1.58969099521155010221e-10  # 0x3DE5D93A, 0x5ACFD57C
_C1 = 4.16666666666666019037e-02  # 0x3FA55555, 0x5555554C
_C2 = -1.38888888888741095749e-03  # 0xBF56C16C, 0x16C15177
_C3 = 2.48015872894767294178e-05  # 0x3EFA01A0, 0x19CB1590
_C4 = -2.75573143513906633035e-07  # 0xBE927E4F, 0x809C52AD
_C5 = 2.08757232129817482790e-09  # 0x3E21EE9E, 0xBDB4B1C4
_C6 = -1.13596475577881948265e-11  # 0xBDA8FAE9, 0xBE8838D4

# exp (e_exp.c): ln 2 in two parts (k * _LN2HI is exact for |k| < 2^11) and the remez
# polynomial of exp's rational form on [-ln2/2, ln2/2].
_LN2HI = 6.93147180369123816490e-01  # 0x3FE62E42, 0xFEE00000
_LN2LO = 1.90821492927058770002e-10  # 0x3DEA39EF, 0x35793C76
_INVLN2 = 1.44269504088896338700e00  # 0x3FF71547, 0x652B82FE
_P1 = 1.66666666666666019037e-01  # 0x3FC55555, 0x5555553E
_P2 = -2.77777777770155933842e-03  # 0xBF66C16C, 0x16BEBD93
_P3 = 6.61375632143793436117e-05  # 0x3F11566A, 0xAF25DE2C
_P4 = -1.65339022054652515390e-06  # 0xBEBBBD41, 0xC5D26BF1
_P5 = 4.13813679705723846039e-08  # 0x3E663769, 0x72BEA4D0
# Beyond these exp is inf or 0 anyway; clamping keeps 2^k's two halves normal doubles.
_EXP_HIGH = 710.0
_EXP_LOW = -746.0

# atan on [0, 7/16) with the odd polynomial of s_atan.c.
_AT0 = 3.33333333333329318027e-01  # 0x3FD55555, 0x5555550D
_AT1 = -1.99999999998764832476e-01  # 0xBFC99999, 0x9998EBC4
_AT2 = 1.42857142725034663711e-01  # 0x3FC24924, 0x920083FF
_AT3 = -1.11111104054623557880e-01  # 0xBFBC71C6, 0xFE231671
_AT4 = 9.09088713343650656196e-02  # 0x3FB745CD, 0xC54C206E
_AT5 = -7.69187620504482999495e-02  # 0xBFB3B0F2, 0xAF749A6D
_AT6 = 6.66107313738753120669e-02  # 0x3FB10D66, 0xA0D03D51
_AT7 = -5.83357013379057348645e-02  # 0xBFADDE2D, 0x52DEFD9A
_AT8 = 4.97687799461593236017e-02  # 0x3FA97B4B, 0x24760DEB
_AT9 = -3.65315727442169155270e-02  # 0xBFA2B444, 0x2C6A6C2F
_AT10 = 1.62858201153657823623e-02  # 0x3F90AD3A, 0xE322DA11
# The angle's base as hi + lo for each case and interval of t (see atan2): atan(c),
# pi/2 - atan(c), pi - atan(c) and pi/2 + atan(c) for c = 0, 1/2, 1.  atan(1/2) and atan(1)
# are s_atan.c's atanhi and atanlo; the others are from a 75-digit series.
_ATAN_HALF = (0.4636476090008061, 2.2698777452961687e-17)
_QUARTER_PI = (0.7853981633974483, 3.061616997868383e-17)
_HALF_PI = (1.5707963267948966, 6.123233995736766e-17)
_ATAN_TWO = (1.1071487177940904, 9.40447137356638e-17)  # pi/2 - atan(1/2)
_PI = (3.141592653589793, 1.2246467991473532e-16)
_PI_MINUS_ATAN_HALF = (2.677945044588987, 1.5527705369303147e-16)
_THREE_QUARTER_PI = (2.356194490192345, 9.184850993605148e-17)
_HALF_PI_PLUS_ATAN_HALF = (2.0344439357957027, 2.841996617907152e-17)


@intrinsic
def _double_from_bits(typingctx, bits):
    """The double whose IEEE 754 bit pattern is the int64 ``bits`` (a bit cast)."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return types.float64(types.int64), codegen


@njit(cache=True, forceinline=True)
def _whole(x):
    """``x`` rounded to the nearest whole number, ties to even, for ``|x| < 2^51``."""
    return (x + _TO_WHOLE) - _TO_WHOLE


@njit(cache=True, forceinline=True)
def _pow2(k):
    """2.0**k for a whole ``-1022 <= k <= 1023``, built from its exponent bits."""
    return _double_from_bits(np.int64(k + 1023) << np.int64(52))


@njit(cache=True, forceinline=True)
def _kernel_sin(x, y):
    """sin(x + y) for ``|x| <= pi/4``, ``y`` the tail of the reduced argument (k_sin.c)."""
    z = x * x
    w = z * z
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    v = z * x
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(cache=True, forceinline=True)
def _kernel_cos(x, y):
    """cos(x + y) for ``|x| <= pi/4``, ``y`` the tail of the reduced argument (k_cos.c)."""
    z = x * x
    w = z * z
    r = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(cache=True, forceinline=False)
def sincos(x):
    """sin(x) and cos(x) from one reduction of ``x`` by pi/2.

    Parameters
    ----------
    x : float
        Angle (rad).

    Returns
    -------
    s, c : float
        sin(x) and cos(x), within 1 ulp of the C library's for ``|x| < REDUCE_LIMIT``; NaN
        beyond it and for inf and NaN.  No branch: an out-of-range ``x`` is replaced by NaN
        with a select.
    """
    x = x if abs(x) < REDUCE_LIMIT else math.nan
    fn = _whole(x * _INVPIO2)
    # Cody and Waite's reduction x - fn * pi/2 with pi/2 = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_3T
    # (152 bits): the first product and difference are exact, and each later subtraction's
    # rounding error is kept, so that the remainder stays accurate near a multiple of pi/2.
    t = x - fn * _PIO2_1
    w = fn * _PIO2_2
    r = t - w
    error = (t - r) - w
    t = r
    w = fn * _PIO2_3
    r = t - w
    error += (t - r) - w
    tail = fn * _PIO2_3T - error
    y0 = r - tail
    y1 = (r - y0) - tail
    s = _kernel_sin(y0, y1)
    c = _kernel_cos(y0, y1)
    quadrant = np.int64(fn) & 3
    odd = (quadrant & 1) == 1
    sine = c if odd else s
    cosine = s if odd else c
    sine = -sine if (quadrant & 2) != 0 else sine
    cosine = -cosine if ((quadrant + 1) & 2) != 0 else cosine
    return sine, cosine


@njit(cache=True, forceinline=False)
def sin(x):
    """sin(x) (x in rad), as :func:`sincos`'s first value."""
    return sincos(x)[0]


@njit(cache=True, forceinline=False)
def cos(x):
    """cos(x) (x in rad), as :func:`sincos`'s second value."""
    return sincos(x)[1]


# error_model="numpy": no check for a division by zero (which cannot happen here), whose branch
# to raising keeps LLVM from vectorising a loop over the function.
@njit(cache=True, error_model="numpy", forceinline=False)
def exp(x):
    """e^x, within 1 ulp of the C library's over the whole double range.

    Parameters
    ----------
    x : float

    Returns
    -------
    float
        +inf for ``x`` above about 709.78, 0 below about -745.13, NaN for NaN; subnormal
        results are rounded once, as the C library rounds them.
    """
    xc = _EXP_HIGH if x > _EXP_HIGH else x
    xc = _EXP_LOW if xc < _EXP_LOW else xc
    kf = _whole(xc * _INVLN2)
    # NaN would reach the integer conversion below, whose result LLVM leaves undefined.
    kf = 0.0 if kf != kf else kf
    hi = xc - kf * _LN2HI
    lo = kf * _LN2LO
    r = hi - lo
    z = r * r
    c = r - z * (_P1 + z * (_P2 + z * (_P3 + z * (_P4 + z * _P5))))
    y = 1.0 + ((r * c) / (2.0 - c) - lo + hi)
    # 2^k in two halves, each a normal double for |k| <= 1077: the first product is exact and
    # the second rounds once, also into the subnormals.
    k = np.int64(kf)
    k1 = k >> 1
    return (y * _pow2(k1)) * _pow2(k - k1)


@njit(cache=True, forceinline=True)
def _atan_base(low, mid, swap, negative_x, part):
    """Part ``part`` (0: hi, 1: lo) of the base angle of :func:`atan2`'s case, by selects."""
    direct = 0.0 if low else (_ATAN_HALF[part] if mid else _QUARTER_PI[part])
    from_half_pi = _HALF_PI[part] if low else (_ATAN_TWO[part] if mid else _QUARTER_PI[part])
    from_pi = _PI[part] if low else (_PI_MINUS_ATAN_HALF[part] if mid else _THREE_QUARTER_PI[part])
    past_half_pi = (
        _HALF_PI[part]
        if low
        else (_HALF_PI_PLUS_ATAN_HALF[part] if mid else _THREE_QUARTER_PI[part])
    )
    return (past_half_pi if swap else from_pi) if negative_x else (from_half_pi if swap else direct)


# error_model="numpy": as for exp.
@njit(cache=True, error_model="numpy", forceinline=False)
def atan2(y, x):
    """The angle of the point (x, y), in [-pi, pi] (rad).

    Parameters
    ----------
    y, x : float

    Returns
    -------
    float
        Within 2 ulp of the C library's ``atan2``, with IEEE 754's values for signed zeros
        and infinities and NaN for NaN.  No branch (the cases are selects).
    """
    ax = abs(x)
    ay = abs(y)
    # atan of t = min/max in [0, 1]; a ratio above 1 is pi/2 - atan(1/ratio).  Both zero
    # count as t = 0 and both infinite as t = 1, IEEE 754's atan2 of those.
    swap = ay > ax
    big = ay if swap else ax
    small = ax if swap else ay
    # (Both zero divide 0 by 1, not 0 by 0.)
    t = small / (1.0 if big == 0.0 else big)
    t = 1.0 if small == math.inf else t
    # s_atan.c's intervals of t: [0, 7/16) as is, [7/16, 11/16) about 1/2, [11/16, 1] about 1.
    low = t < 0.4375
    mid = t < 0.6875
    centre = 0.0 if low else (0.5 if mid else 1.0)
    reduced = (t - centre) / (1.0 + centre * t)
    # |angle| = base -/+ atan(reduced): atan(t) itself for x >= 0 (-0 excluded) and a ratio
    # up to 1, pi/2 - atan(t) above 1, pi - atan(t) for x < 0, pi/2 + atan(t) for both.
    negative_x = math.copysign(1.0, x) < 0.0
    hi = _atan_base(low, mid, swap, negative_x, 0)
    lo = _atan_base(low, mid, swap, negative_x, 1)
    reduced = reduced if swap == negative_x else -reduced
    z = reduced * reduced
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    angle = hi - ((reduced * (s1 + s2) - lo) - reduced)
    return math.copysign(angle, y)
