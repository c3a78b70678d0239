"""The twist KF with wheel encoders and a gyro: state [v, ω, b_g] (``sensors.twist_kind``).

Prediction: [v, ω] as in ``neurotrack.estimation.kalman.kf_predict`` (report eqs. 38-39
corrected: V + B τ, P + Q), the gyro bias unchanged, b_g⁻ = b_g, with the random walk's
variance σ_b² dt added to its own diagonal (A = I, so the cross-covariances carry over).

Measurement (``neurotrack.wheel_sensors``): z = [ω̃_R, ω̃_L, g] with

    H = [[1/r,  l/r, 0],
         [1/r, -l/r, 0],
         [0,    1,   1]]

    R = [[σ_q² + σ_w² + σ_s² ω̂_R²,  c_w,                      0  ],
         [c_w,                      σ_q² + σ_w² + σ_s² ω̂_L²,  0  ],
         [0,                        0,                        σ_g²]]

σ_q² = 2 Δ²/12 / T² is the difference of two independent uniform quantisation errors of
one tick Δ over the reading period T; σ_s² ω̂² the slip's (the relative error of the
counted rotation times the wheel speed of the prior); σ_g² the gyro's white noise.

An encoder reading is the mean wheel speed over its period, the state the speed at the
period's end.  The part of the difference that the commanded torque explains (the
acceleration a = B τ / Δt, held over the period: ω(end) - mean = ω̇ T / 2) is added to the
reading (:func:`encoder_to_end`); the part of the process noise (a random walk of
per-step variance q over P = T/Δt steps, trapezoid-integrated: q (4P² - 1) / (12 P)) is
σ_w² = (q_v + l² q_ω)/r² · (4P² - 1)/(12 P) on each wheel and c_w = (q_v - l² q_ω)/r² ·
(4P² - 1)/(12 P) between the two (the same v noise drives both).  The update is
:func:`linear_update`: Joseph form, gated on the NIS like ``kf_update``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.estimation.kalman import kf_predict
from neurotrack.estimation.linalg import matmul, spd_inverse, symmetrize
from neurotrack.params import (
    WF_GYRO_VAR,
    WF_HALF_TRACK,
    WF_RADIUS,
    WF_SLIP_VAR,
    WF_WHEEL_COV,
    WF_WHEEL_VAR,
)


@njit(cache=True, forceinline=True)
def wheel_kf_predict(x, p, b, u, q, q_bias, x_out, p_out):
    """Prediction of [v, ω, b_g]: :func:`kf_predict` on [v, ω], b_g held, P₂₂ += q_bias.

    Parameters
    ----------
    x : ndarray, shape (3,)
        Posterior [v̂, ω̂, b̂_g] (m/s, rad/s, rad/s).
    p : ndarray, shape (3, 3)
        Its covariance.
    b, u, q
        As for :func:`kf_predict` (2×2 B Δt, torques [τ_R, τ_L] N·m, 2×2 Q).
    q_bias : float
        σ_b² dt, the bias random walk's variance per step, (rad/s)².
    x_out, p_out : ndarray
        Receive the prior (may alias ``x``, ``p``).
    """
    kf_predict(x, p, b, u, q, x_out, p_out)
    x_out[2] = x[2]
    for i in range(2):
        p_out[i, 2] = p[i, 2]
        p_out[2, i] = p[2, i]
    p_out[2, 2] = p[2, 2] + q_bias


@njit(cache=True, forceinline=False)
def wheel_measurement(x, radius, half_track, wheel_var, wheel_cov, slip_var, gyro_var, h, r):
    """H and R of an encoders + gyro reading at the prior ``x`` (see the module text).

    Parameters
    ----------
    x : ndarray, shape (3,)
        Prior [v̂, ω̂, b̂_g].
    radius, half_track : float
        r, l, m.
    wheel_var, wheel_cov : float
        σ_q² + σ_w² and c_w, (rad/s)².
    slip_var, gyro_var : float
        σ_s² (relative), σ_g² ((rad/s)²).
    h, r : ndarray, shape (3, 3)
        Receive H and R.
    """
    for i in range(3):
        for j in range(3):
            h[i, j] = 0.0
            r[i, j] = 0.0
    h[0, 0] = h[1, 0] = 1.0 / radius
    h[0, 1] = half_track / radius
    h[1, 1] = -half_track / radius
    h[2, 1] = 1.0
    h[2, 2] = 1.0
    w_r = (x[0] + half_track * x[1]) / radius
    w_l = (x[0] - half_track * x[1]) / radius
    r[0, 0] = wheel_var + slip_var * w_r * w_r
    r[1, 1] = wheel_var + slip_var * w_l * w_l
    r[0, 1] = r[1, 0] = wheel_cov
    r[2, 2] = gyro_var


@njit(cache=True, forceinline=True)
def encoder_to_end(z, b, u, dt, read_time, radius, half_track, z_out):
    """Move the encoders' mean wheel speeds to the end of their period.

    ω̃ + ω̇ T/2 per wheel, with [v̇, ω̇] = B u / Δt the acceleration the torques u imply
    (held over the period); the gyro reading is copied.

    Parameters
    ----------
    z : ndarray, shape (3,)
        Reading (ω̃_R, ω̃_L, g), rad/s.
    b : ndarray, shape (2, 2)
        B Δt of the KF.
    u : ndarray, shape (2,)
        Torques [τ_R, τ_L], N·m.
    dt, read_time : float
        Δt and T, s.
    radius, half_track : float
        r, l, m.
    z_out : ndarray, shape (3,)
        Receives the moved reading.
    """
    a_v = (b[0, 0] * u[0] + b[0, 1] * u[1]) / dt
    a_w = (b[1, 0] * u[0] + b[1, 1] * u[1]) / dt
    half = 0.5 * read_time
    z_out[0] = z[0] + half * (a_v + half_track * a_w) / radius
    z_out[1] = z[1] + half * (a_v - half_track * a_w) / radius
    z_out[2] = z[2]


@njit(cache=True, forceinline=False)
def linear_update(x, p, z, h, r, gate, x_out, p_out, work):
    """Kalman update of a linear reading z = H x + noise, in Joseph form, gated on its NIS.

    y = z - H x,  S = H P Hᵀ + R,  K = P Hᵀ S⁻¹,  x₊ = x + K y,
    P₊ = (I - K H) P (I - K H)ᵀ + K R Kᵀ (symmetric PSD for any gain).

    Parameters
    ----------
    x, p : ndarray, shapes (n,), (n, n)
        Prior mean and covariance.
    z : ndarray, shape (m,)
        Reading.
    h : ndarray, shape (m, n)
        Measurement matrix.
    r : ndarray, shape (m, m)
        Measurement noise covariance.
    gate : float
        χ² gate on the NIS yᵀS⁻¹y (``inf``: none); above it the reading is rejected.
    x_out, p_out : ndarray
        Receive the posterior (the prior when rejected); may alias ``x``, ``p``.
    work : ndarray, shape (6, N, N), N >= max(n, m)
        Scratch space.

    Returns
    -------
    tuple
        (nis, accepted); NaN and rejected when S is not positive definite.
    """
    n, m = x.shape[0], z.shape[0]
    s, s_inv, chol, pht, k, a = work[0], work[1], work[2], work[3], work[4], work[5]
    # P Hᵀ (n × m) and S = H P Hᵀ + R (m × m).
    matmul(p[:n, :n], h[:m, :n].T, pht[:n, :m])
    for i in range(m):
        for j in range(m):
            acc = r[i, j]
            for c in range(n):
                acc += h[i, c] * pht[c, j]
            s[i, j] = acc
    if not spd_inverse(s[:m, :m], s_inv[:m, :m], chol[:m, :m]):
        for i in range(n):
            x_out[i] = x[i]
            for j in range(n):
                p_out[i, j] = p[i, j]
        return math.nan, False
    y = chol[0]  # the factor is spent: its first row holds the innovation
    for i in range(m):
        acc = z[i]
        for c in range(n):
            acc -= h[i, c] * x[c]
        y[i] = acc
    nis = 0.0
    for i in range(m):
        for j in range(m):
            nis += y[i] * s_inv[i, j] * y[j]
    if nis > gate:
        for i in range(n):
            x_out[i] = x[i]
            for j in range(n):
                p_out[i, j] = p[i, j]
        return nis, False
    matmul(pht[:n, :m], s_inv[:m, :m], k[:n, :m])
    for i in range(n):
        acc = x[i]
        for j in range(m):
            acc += k[i, j] * y[j]
        x_out[i] = acc
    # A = I - K H (n × n); then P₊ = A P Aᵀ + K R Kᵀ, built in s (A P) and p_out.
    for i in range(n):
        for j in range(n):
            acc = 1.0 if i == j else 0.0
            for c in range(m):
                acc -= k[i, c] * h[c, j]
            a[i, j] = acc
    matmul(a[:n, :n], p[:n, :n], s[:n, :n])  # A P
    matmul(k[:n, :m], r[:m, :m], pht[:n, :m])  # K R
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for c in range(n):
                acc += s[i, c] * a[j, c]
            for c in range(m):
                acc += pht[i, c] * k[j, c]
            p_out[i, j] = acc
    symmetrize(p_out)
    return nis, True


@njit(cache=True, forceinline=True)
def implied_twist(z, radius, half_track):
    """The [v, ω] the encoders' wheel speeds imply: (r(ω_R + ω_L)/2, r(ω_R - ω_L)/(2l))."""
    return 0.5 * radius * (z[0] + z[1]), 0.5 * radius * (z[0] - z[1]) / half_track


@njit(cache=True, forceinline=False)
def fuse_wheels(model, use_kf, twist_hat, twist_cov, reading, gate):
    """Fuse an encoders + gyro reading (ω̃_R, ω̃_L, g) into the twist filter.

    With the KF: :func:`wheel_measurement` at the prior, then :func:`linear_update`; with
    no velocity filter, the [v, ω] the encoders imply (:func:`implied_twist`).

    Parameters
    ----------
    model : ndarray, shape (N_WHEEL_FILTER,)
        ``Estimator.wheel_filter`` (``neurotrack.params.wheel_filter``).
    use_kf : bool
    twist_hat, twist_cov : ndarray, shapes (3,), (3, 3)
        Prior [v̂, ω̂, b̂_g], replaced by the posterior.
    reading : ndarray, shape (≥ 3,)
        rad/s.
    gate : float
        χ² gate on the NIS (``inf``: none).

    Returns
    -------
    tuple
        (NIS (NaN without a KF), accepted).
    """
    radius, half_track = model[WF_RADIUS], model[WF_HALF_TRACK]
    if not use_kf:
        twist_hat[0], twist_hat[1] = implied_twist(reading, radius, half_track)
        return math.nan, True
    h = np.empty((3, 3))
    r = np.empty((3, 3))
    wheel_measurement(
        twist_hat,
        radius,
        half_track,
        model[WF_WHEEL_VAR],
        model[WF_WHEEL_COV],
        model[WF_SLIP_VAR],
        model[WF_GYRO_VAR],
        h,
        r,
    )
    return linear_update(
        twist_hat, twist_cov, reading[:3], h, r, gate, twist_hat, twist_cov, np.empty((6, 3, 3))
    )
