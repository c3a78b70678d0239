"""Small dense linear algebra for the filters, written out for n ≤ 3.

Inside the compiled loop these beat calls into LAPACK (whose per-call overhead dwarfs a
3×3 factorisation) and allocate nothing: every function writes into arrays it is given.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def cholesky_lower(a, out):
    """Lower Cholesky factor L of a symmetric matrix, L Lᵀ = a.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Symmetric matrix (only the lower triangle is read).
    out : ndarray, shape (n, n)
        Receives L (upper triangle set to 0).

    Returns
    -------
    bool
        False if ``a`` is not positive definite (a pivot ≤ 0 or not finite).
    """
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        out[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= out[i, k] * out[j, k]
            out[i, j] = s / d
    return True


@njit(cache=True)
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


@njit(cache=True)
def symmetrize(p):
    """Replace p by (p + pᵀ)/2 in place: rounding makes updated covariances drift apart."""
    n = p.shape[0]
    for i in range(n):
        for j in range(i):
            m = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = m
            p[j, i] = m


@njit(cache=True)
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


@njit(cache=True)
def matmul(a, b, out):
    """out = a b for small dense matrices (``out`` must not alias ``a`` or ``b``)."""
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for m in range(a.shape[1]):
                acc += a[i, m] * b[m, j]
            out[i, j] = acc


@njit(cache=True)
def sub_matmul_t(c, a, b, out):
    """out = c - a bᵀ for small dense matrices (``out`` may alias ``c`` only)."""
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            acc = c[i, j]
            for m in range(a.shape[1]):
                acc -= a[i, m] * b[j, m]
            out[i, j] = acc


@njit(cache=True)
def quadratic_form(y, m):
    """yᵀ M y."""
    acc = 0.0
    for i in range(y.shape[0]):
        row = 0.0
        for j in range(y.shape[0]):
            row += m[i, j] * y[j]
        acc += y[i] * row
    return acc
