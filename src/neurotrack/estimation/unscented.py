"""Unscented Kalman filter on the pose p = [x, y, θ], report eqs. (10)-(24), (43), (44) corrected.

The motion model is (43) or an exact arc, by ``estimator.motion_model``
(``neurotrack.estimation.pose_model``).

Scaled sigma points (docs/theory.md §9, correction 7; the report's (11)-(15) are the unscaled set):
λ = α²(n + κ) - n, χ₀ = x̂, χ_i = x̂ + [√((n+λ)P)]_i, χ_{i+n} = x̂ - [√((n+λ)P)]_i with
the lower Cholesky factor, weights W₀ᵐ = λ/(n+λ), W₀ᶜ = λ/(n+λ) + 1 - α² + β,
Wᵢ = 1/(2(n+λ)); 2n + 1 = 7 points for n = 3.

Angles enter through an ``angle`` index instead of FilterPy's ``mean_fn`` / ``residual_fn``
/ ``state_add`` callables (a compiled function that takes functions cannot be cached): the
component it names is averaged as a circular mean and differenced and added modulo 2π.

Like FilterPy 2.0's ``UnscentedKalmanFilter``, the update draws fresh sigma points from
the predicted (x̂⁻, P⁻) — P⁻ including Q — and maps those through h (eq. 19 corrected,
docs/theory.md §9, correction 8), rather than reusing the propagated points of the prediction.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.estimation.linalg import (
    cholesky3,
    copy_matrix,
    copy_vector,
    matmul,
    quadratic_form,
    repair_covariance,
    spd_inverse,
    sub_matmul_t,
    symmetrize,
)
from neurotrack.estimation.pose_model import ANGLE, pose_motion


def sigma_weights(n: int, alpha: float, beta: float, kappa: float):
    """Scaled sigma-point weights (Merwe), docs/theory.md §9, correction 7.

    Returns
    -------
    tuple
        (wm, wc, n_plus_lambda): mean and covariance weights, shape (2n+1,), and n + λ.
    """
    lam = alpha * alpha * (n + kappa) - n
    c = 0.5 / (n + lam)
    wm = np.full(2 * n + 1, c)
    wc = np.full(2 * n + 1, c)
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + (1.0 - alpha * alpha + beta)
    return wm, wc, n + lam


@njit(cache=True, forceinline=True)
def _scaled_cholesky(p, scale):
    """:func:`cholesky3` of scale·p (3×3): (ok, l00, l10, l20, l11, l21, l22)."""
    return cholesky3(
        scale * p[0, 0],
        scale * p[1, 0],
        scale * p[2, 0],
        scale * p[1, 1],
        scale * p[2, 1],
        scale * p[2, 2],
    )


@njit(cache=True, forceinline=True)
def sigma_points(x, p, n_plus_lambda, out, work):
    """Scaled sigma points around a pose (x, P), report eqs. (10), (12), (14) corrected.

    χ₀ = x, χ₁₊ᵢ = x + Lᵢ, χ₄₊ᵢ = x - Lᵢ with Lᵢ the columns of the lower Cholesky factor
    of (n + λ)P, n = 3 (on scalars, :func:`cholesky3`: this runs at every step).

    Parameters
    ----------
    x : ndarray, shape (3,)
    p : ndarray, shape (3, 3)
        Covariance; if its Cholesky factorisation fails it is repaired in place
        (symmetrised, then jittered; see ``repair_covariance``).
    n_plus_lambda : float
        n + λ.
    out : ndarray, shape (7, 3)
        Receives the points, one per row.
    work : ndarray, shape (2, 3, 3)
        Scratch space for a repair.

    Returns
    -------
    int
        Number of covariance repairs made (0 or 1).
    """
    repairs = 0
    ok, l00, l10, l20, l11, l21, l22 = _scaled_cholesky(p, n_plus_lambda)
    if not ok:
        repairs = repair_covariance(p, work[0])
        ok, l00, l10, l20, l11, l21, l22 = _scaled_cholesky(p, n_plus_lambda)
    x0, x1, x2 = x[0], x[1], x[2]
    out[0, 0], out[0, 1], out[0, 2] = x0, x1, x2
    # Columns of L: (l00, l10, l20), (0, l11, l21), (0, 0, l22).
    out[1, 0], out[1, 1], out[1, 2] = x0 + l00, x1 + l10, x2 + l20
    out[2, 0], out[2, 1], out[2, 2] = x0, x1 + l11, x2 + l21
    out[3, 0], out[3, 1], out[3, 2] = x0, x1, x2 + l22
    out[4, 0], out[4, 1], out[4, 2] = x0 - l00, x1 - l10, x2 - l20
    out[5, 0], out[5, 1], out[5, 2] = x0, x1 - l11, x2 - l21
    out[6, 0], out[6, 1], out[6, 2] = x0, x1, x2 - l22
    return repairs


@njit(cache=True, forceinline=True)
def weighted_moments(sigmas, wm, wc, noise, angle, angle_mean, mean, cov):
    """Weighted mean and covariance of 3-component sigma points, given the angle's mean.

    mean = Σ Wᵢᵐ χᵢ for the components but ``angle`` (2 or -1 for none), which takes
    ``angle_mean``; cov = Σ Wᵢᶜ (χᵢ ⊖ mean)(χᵢ ⊖ mean)ᵀ + noise, ⊖ wrapping the angle.
    The part of :func:`unscented_transform` after the circular mean, written out on
    scalars for n = 3 (five times faster than loops over a run-time n).
    """
    npts = sigmas.shape[0]
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    for i in range(npts):
        m0 += wm[i] * sigmas[i, 0]
        m1 += wm[i] * sigmas[i, 1]
        m2 += wm[i] * sigmas[i, 2]
    if angle == 2:
        m2 = angle_mean
    mean[0], mean[1], mean[2] = m0, m1, m2
    c00, c01, c02 = noise[0, 0], noise[0, 1], noise[0, 2]
    c11, c12, c22 = noise[1, 1], noise[1, 2], noise[2, 2]
    for i in range(npts):
        w = wc[i]
        d0 = sigmas[i, 0] - m0
        d1 = sigmas[i, 1] - m1
        d2 = sigmas[i, 2] - m2
        if angle == 2:
            d2 = wrap_angle(d2)
        c00 += w * d0 * d0
        c01 += w * d0 * d1
        c02 += w * d0 * d2
        c11 += w * d1 * d1
        c12 += w * d1 * d2
        c22 += w * d2 * d2
    cov[0, 0], cov[1, 1], cov[2, 2] = c00, c11, c22
    cov[0, 1] = cov[1, 0] = c01
    cov[0, 2] = cov[2, 0] = c02
    cov[1, 2] = cov[2, 1] = c12


@njit(cache=True, forceinline=False)
def unscented_transform(sigmas, wm, wc, noise, angle, mean, cov):
    """Mean and covariance of weighted sigma points, report eqs. (17), (18), (20), (21).

    mean = Σ Wᵢᵐ χᵢ (circular mean atan2(Σ Wᵢᵐ sin, Σ Wᵢᵐ cos) for component ``angle``),
    cov = Σ Wᵢᶜ (χᵢ ⊖ mean)(χᵢ ⊖ mean)ᵀ + noise, ⊖ wrapping the angle component.
    The pure function of FilterPy's ``unscented_transform(sigmas, Wm, Wc, noise_cov,
    mean_fn, residual_fn)``, with the angle hook as an index.

    Parameters
    ----------
    sigmas : ndarray, shape (N, 3)
        Transformed sigma points, one per row: 3-component states such as the pose
        [x, y, θ] (the state and measurement of the pose filters).
    wm, wc : ndarray, shape (N,)
        Mean and covariance weights.
    noise : ndarray, shape (3, 3)
        Additive noise covariance (Q or R).
    angle : int
        Index of the angle component (2), or -1 for none.
    mean : ndarray, shape (3,)
        Receives the mean.
    cov : ndarray, shape (3, 3)
        Receives the covariance.
    """
    angle_mean = 0.0
    if angle >= 0:
        s = 0.0
        c = 0.0
        for i in range(sigmas.shape[0]):
            s += wm[i] * math.sin(sigmas[i, angle])
            c += wm[i] * math.cos(sigmas[i, angle])
        angle_mean = math.atan2(s, c)
    weighted_moments(sigmas, wm, wc, noise, angle, angle_mean, mean, cov)


@njit(cache=True, forceinline=True)
def ukf_predict(
    x, p, v, omega, dt, model, q, wm, wc, n_plus_lambda, x_out, p_out, sig, sig_f, work
):
    """UKF prediction through the pose model, report eqs. (16)-(18).

    χᵢ⁻ = f(χᵢ, u) with f the motion model (the Euler unicycle (43) or an exact arc),
    then the unscented transform with Q.

    Parameters
    ----------
    x, p : ndarray, shapes (3,), (3, 3)
        Posterior pose and covariance at step k (``p`` may be repaired in place).
    v, omega : float
        The model's input (``pose_model.motion_input``): the velocity-filter estimate
        [v̂, ω̂] at step k, or its mean with the prior at k + 1.
    dt : float
        Step, s.
    model : int
        ``MOTION_*`` code of the motion model.
    q : ndarray, shape (3, 3)
        Process noise covariance per step.
    wm, wc, n_plus_lambda
        From :func:`sigma_weights`.
    x_out, p_out : ndarray
        Receive the prior at k + 1 (must not alias ``x``, ``p``).
    sig, sig_f : ndarray, shape (7, 3)
        Scratch space for the sigma points and their images.
    work : ndarray, shape (2, 3, 3)
        Scratch space.

    Returns
    -------
    int
        Covariance repairs made.
    """
    repairs = sigma_points(x, p, n_plus_lambda, sig, work)
    # The circular mean of the propagated headings θᵢ + ω dt (the same in every model) from
    # the sines and cosines the motion model needs anyway (angle addition): 2 instead of 14
    # trig calls.
    cw, sw = math.cos(omega * dt), math.sin(omega * dt)
    s_sum = 0.0
    c_sum = 0.0
    for i in range(sig.shape[0]):
        # θᵢ read once and its sine and cosine taken before the (inlined) motion model, so
        # that LLVM computes them once for both: read again after the stores into sig_f,
        # which it cannot tell from sig, θᵢ would be a new value, and its sines new calls.
        theta = sig[i, 2]
        c, s = math.cos(theta), math.sin(theta)
        sig_f[i, 0], sig_f[i, 1], sig_f[i, 2] = pose_motion(
            sig[i, 0], sig[i, 1], theta, v, omega, dt, model
        )
        s_sum += wm[i] * (s * cw + c * sw)
        c_sum += wm[i] * (c * cw - s * sw)
    weighted_moments(sig_f, wm, wc, q, ANGLE, math.atan2(s_sum, c_sum), x_out, p_out)
    return repairs


@njit(cache=True, forceinline=False)
def ukf_update(x, p, z, r, wm, wc, n_plus_lambda, gate, x_out, p_out, sig, work):
    """UKF update with the pose measurement (44), report eqs. (19)-(24) corrected.

    Sigma points χᵢ are drawn from the prior (x⁻, P⁻); Zᵢ = h(χᵢ) = χᵢ; (ẑ, S) by the
    unscented transform with R; P_xz = Σ Wᵢᶜ (χᵢ ⊖ x⁻)(Zᵢ ⊖ ẑ)ᵀ; K = P_xz S⁻¹;
    x₊ = x⁻ ⊕ K (z ⊖ ẑ) (the line the report labels "(33)"); P₊ = P⁻ - K S Kᵀ (24).

    Parameters
    ----------
    x, p : ndarray, shapes (3,), (3, 3)
        Prior (``p`` may be repaired in place).
    z : ndarray, shape (3,)
        Pose reading [x, y, θ].
    r : ndarray, shape (3, 3)
        Measurement noise covariance.
    wm, wc, n_plus_lambda
        From :func:`sigma_weights`.
    gate : float
        χ² gate on the NIS (``inf``: none).
    x_out, p_out : ndarray
        Receive the posterior (the prior when rejected); must not alias the inputs.
    sig : ndarray, shape (7, 3)
        Scratch space.
    work : ndarray, shape (5, 3, 3)
        Scratch space.

    Returns
    -------
    tuple
        (nis, accepted, repairs).
    """
    n = x.shape[0]
    repairs = sigma_points(x, p, n_plus_lambda, sig, work)
    s, s_inv, chol, pxz, ks = work[0], work[1], work[2], work[3], work[4]
    zhat = x_out  # holds ẑ until the state update
    unscented_transform(sig, wm, wc, r, ANGLE, zhat, s)
    for a in range(n):
        for b in range(n):
            pxz[a, b] = 0.0
    for i in range(sig.shape[0]):
        for a in range(n):
            dx = sig[i, a] - x[a]
            if a == ANGLE:
                dx = wrap_angle(dx)
            for b in range(n):
                dz = sig[i, b] - zhat[b]
                if b == ANGLE:
                    dz = wrap_angle(dz)
                pxz[a, b] += wc[i] * dx * dz
    if not spd_inverse(s, s_inv, chol):
        copy_vector(x_out, x)
        copy_matrix(p_out, p)
        return math.nan, False, repairs
    y = ks[0]  # scratch: the innovation is used up before K S is formed in ``ks``
    for a in range(n):
        y[a] = z[a] - zhat[a]
    y[ANGLE] = wrap_angle(y[ANGLE])
    nis = quadratic_form(y, s_inv)
    if nis > gate:
        copy_vector(x_out, x)
        copy_matrix(p_out, p)
        return nis, False, repairs
    matmul(pxz, s_inv, chol)  # K = P_xz S⁻¹
    for a in range(n):
        acc = x[a]
        for b in range(n):
            acc += chol[a, b] * y[b]
        x_out[a] = acc
    x_out[ANGLE] = wrap_angle(x_out[ANGLE])
    matmul(chol, s, ks)  # K S (overwrites the innovation)
    sub_matmul_t(p, ks, chol, p_out)  # P⁻ - (K S) Kᵀ
    symmetrize(p_out)
    return nis, True, repairs
