"""Small dense linear algebra for the filters, written out for n ≤ 3.

Inside the compiled loop these beat calls into LAPACK (whose per-call overhead dwarfs a
3×3 factorisation) and allocate nothing: every function writes into arrays it is given.
"""

from __future__ import annotations

import math

from numba import njit


# Copies as loops, not slice assignments (``dst[:] = src``): numba compiles a slice
# assignment's broadcasting and its error message for each array type it meets, about 0.3 s
# each of a cold start and 0.8 s more for the first (the message's string code).
@njit(cache=True, forceinline=True)
def copy_vector(dst, src):
    """``dst[i] = src[i]`` for each i of ``dst``; ``src`` at least as long."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(cache=True, forceinline=True)
def copy_matrix(dst, src):
    """``dst[i, j] = src[i, j]`` for each (i, j) of ``dst``; ``src`` at least as large."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, forceinline=True)
def cholesky3(a00, a10, a20, a11, a21, a22):
    """Lower Cholesky factor L of a symmetric 3×3 matrix, L Lᵀ = a, on scalars.

    The one Cholesky factorisation of the package, written out for n = 3 (it runs several
    times per step): l00 = √a00, l10 = a10/l00, l20 = a20/l00, l11 = √(a11 - l10²),
    l21 = (a21 - l20 l10)/l11, l22 = √(a22 - l20² - l21²).

    Parameters
    ----------
    a00, a10, a20, a11, a21, a22 : float
        The lower triangle of a.

    Returns
    -------
    tuple
        (ok, l00, l10, l20, l11, l21, l22): ok is False (and the entries 0) if ``a`` is not
        positive definite (a pivot ≤ 0 or not finite).
    """
    if not a00 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l00 = math.sqrt(a00)
    l10 = a10 / l00
    l20 = a20 / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l11 = math.sqrt(d1)
    l21 = (a21 - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return True, l00, l10, l20, l11, l21, math.sqrt(d2)


@njit(cache=True, forceinline=False)
def cholesky_lower(a, out):
    """Lower Cholesky factor L of a symmetric matrix, L Lᵀ = a, for n ≤ 3.

    :func:`cholesky3` of ``a`` bordered by the identity to 3×3 (which leaves the leading
    entries of the factor, and whether it exists, unchanged).

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Symmetric matrix (only the lower triangle is read).
    out : ndarray, shape (n, n)
        Receives L (upper triangle set to 0); left as it was if ``a`` is not positive
        definite.

    Returns
    -------
    bool
        False if ``a`` is not positive definite (a pivot ≤ 0 or not finite).
    """
    n = a.shape[0]
    a10 = a[1, 0] if n > 1 else 0.0
    a11 = a[1, 1] if n > 1 else 1.0
    a20 = a[2, 0] if n > 2 else 0.0
    a21 = a[2, 1] if n > 2 else 0.0
    a22 = a[2, 2] if n > 2 else 1.0
    ok, l00, l10, l20, l11, l21, l22 = cholesky3(a[0, 0], a10, a20, a11, a21, a22)
    if not ok:
        return False
    out[0, 0] = l00
    if n > 1:
        out[0, 1], out[1, 0], out[1, 1] = 0.0, l10, l11
    if n > 2:
        out[0, 2], out[1, 2] = 0.0, 0.0
        out[2, 0], out[2, 1], out[2, 2] = l20, l21, l22
    return True


@njit(cache=True, forceinline=False)
def spd_inverse(a, out, work):
    """Inverse of a symmetric positive-definite matrix through its Cholesky factor.

    Parameters
    ----------
    a : ndarray, shape (n, n)
    out : ndarray, shape (n, n)
        Receives a⁻¹ (symmetric).
    work : ndarray, shape (n, n)
        Scratch space (holds L, then L⁻¹).

    Returns
    -------
    bool
        False if ``a`` is not positive definite (``out`` is then undefined).
    """
    n = a.shape[0]
    if not cholesky_lower(a, work):
        return False
    # Invert L in place (lower triangular), then a⁻¹ = L⁻ᵀ L⁻¹.
    for j in range(n):
        work[j, j] = 1.0 / work[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= work[i, k] * work[k, j]
            work[i, j] = s / work[i, i]
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += work[k, i] * work[k, j]
            out[i, j] = s
            out[j, i] = s
    return True


@njit(cache=True, forceinline=False)
def symmetrize(p):
    """Replace p by (p + pᵀ)/2 in place: rounding makes updated covariances drift apart."""
    n = p.shape[0]
    for i in range(n):
        for j in range(i):
            m = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = m
            p[j, i] = m


@njit(cache=True, forceinline=False)
def repair_covariance(p, work):
    """Make a covariance positive definite in place; count the repairs made.

    The matrix is symmetrised; while its Cholesky factorisation fails, a jitter
    ε·I is added with ε starting at 1e-12·max(mean diagonal, 1e-12) and growing ×10.

    Parameters
    ----------
    p : ndarray, shape (n, n)
        Covariance, repaired in place.
    work : ndarray, shape (n, n)
        Scratch space.

    Returns
    -------
    int
        0 if ``p`` was already positive definite, else 1.
    """
    symmetrize(p)
    if cholesky_lower(p, work):
        return 0
    n = p.shape[0]
    scale = 0.0
    for i in range(n):
        scale += abs(p[i, i])
    scale = max(scale / n, 1e-12)
    eps = 1e-12 * scale
    for _ in range(40):
        for i in range(n):
            p[i, i] += eps
        if cholesky_lower(p, work):
            return 1
        eps *= 10.0
    return 1


@njit(cache=True, forceinline=False)
def matmul(a, b, out):
    """out = a b for small dense matrices (``out`` must not alias ``a`` or ``b``)."""
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for m in range(a.shape[1]):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@njit(cache=True, forceinline=False)
def sub_matmul_t(c, a, b, out):
    """out = c - a bᵀ for small dense matrices (``out`` may alias ``c`` only)."""
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            acc = c[i, j]
            for m in range(a.shape[1]):
                acc -= a[i, m] * b[j, m]
            out[i, j] = acc


@njit(cache=True, forceinline=False)
def quadratic_form(y, m):
    """yᵀ M y."""
    acc = 0.0
    for i in range(y.shape[0]):
        row = 0.0
        for j in range(y.shape[0]):
            row += m[i, j] * y[j]
        acc += y[i] * row
    return acc
