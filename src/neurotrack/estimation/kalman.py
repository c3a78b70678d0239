"""Linear Kalman filter on the twist V = [v, ω], report eqs. (3)-(7) and (37)-(42) corrected.

Process model (38), (39) with the corrected input matrix (DESIGN §5 items 1-2):

    V_{k+1} = V_k + M̄⁻¹B̄ τ_k Δt + α_k,   M̄⁻¹B̄ = [[1/(m r), 1/(m r)], [l/(I r), -l/(I r)]]

Measurement (40)-(42): z = V + β (H = I), a noisy encoder/IMU reading of the true twist.
The update keeps the covariance in Joseph form.  :func:`identity_update` serves the EKF too
(its measurement is also the identity).
"""

from __future__ import annotations

from numba import njit

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.estimation.linalg import spd_inverse, symmetrize


@njit(cache=True)
def kf_predict(x, p, b, u, q, x_out, p_out):
    """KF prediction with A = I, report eqs. (3), (4), (38), (39).

    x⁻ = x + B u,  P⁻ = P + Q.

    Parameters
    ----------
    x : ndarray, shape (2,)
        Posterior [v̂, ω̂] at step k, m/s, rad/s.
    p : ndarray, shape (2, 2)
        Its covariance.
    b : ndarray, shape (2, 2)
        B = M̄⁻¹B̄ Δt, maps [τ_R, τ_L] (N·m) to a velocity increment.
    u : ndarray, shape (2,)
        Applied wheel torques [τ_R, τ_L] over the step, N·m.
    q : ndarray, shape (2, 2)
        Process noise covariance per step, (m/s)², (rad/s)².
    x_out, p_out : ndarray
        Receive the prior at k + 1 (may alias ``x``, ``p``).
    """
    x0 = x[0] + (b[0, 0] * u[0] + b[0, 1] * u[1])
    x1 = x[1] + (b[1, 0] * u[0] + b[1, 1] * u[1])
    x_out[0] = x0
    x_out[1] = x1
    for i in range(2):
        for j in range(2):
            p_out[i, j] = p[i, j] + q[i, j]


@njit(cache=True)
def identity_update(x, p, z, r, angle, gate, x_out, p_out, work):
    """Kalman update for a direct measurement z = x + noise (H = I), eqs. (5), (6), (40)-(42).

    y = z ⊖ x,  S = P + R,  K = P S⁻¹,  x₊ = x ⊕ K y,
    P₊ = (I - K) P (I - K)ᵀ + K R Kᵀ  (Joseph form: stays symmetric PSD for any gain;
    the report's (7) is the short form, equal only for the optimal gain in exact arithmetic).
    ⊖, ⊕ wrap the angle component ``angle`` (-1 for none) to [-π, π).

    Parameters
    ----------
    x, p : ndarray, shapes (n,), (n, n)
        Prior mean and covariance.
    z : ndarray, shape (n,)
        Measurement.
    r : ndarray, shape (n, n)
        Measurement noise covariance (positive definite).
    angle : int
        Index of the angle component, or -1.
    gate : float
        χ² gate on the NIS yᵀS⁻¹y: above it the reading is rejected (``inf``: no gate).
    x_out, p_out : ndarray
        Receive the posterior (the prior when rejected); must not alias ``x``, ``p``.
    work : ndarray, shape (5, n, n)
        Scratch space.

    Returns
    -------
    tuple
        (nis, accepted): the normalised innovation squared and whether it was applied.
    """
    n = x.shape[0]
    s, s_inv, chol, k, a = work[0], work[1], work[2], work[3], work[4]
    for i in range(n):
        for j in range(n):
            s[i, j] = p[i, j] + r[i, j]
    if not spd_inverse(s, s_inv, chol):
        x_out[:] = x
        p_out[:, :] = p
        return float("nan"), False
    # The innovation is kept in x_out until the gain is applied.
    for i in range(n):
        x_out[i] = z[i] - x[i]
    if angle >= 0:
        x_out[angle] = wrap_angle(x_out[angle])
    nis = 0.0
    for i in range(n):
        for j in range(n):
            nis += x_out[i] * s_inv[i, j] * x_out[j]
    if nis > gate:
        x_out[:] = x
        p_out[:, :] = p
        return nis, False
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += p[i, m] * s_inv[m, j]
            k[i, j] = acc
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += k[i, j] * x_out[j]
        chol[0, i] = acc
    for i in range(n):
        x_out[i] = x[i] + chol[0, i]
    if angle >= 0:
        x_out[angle] = wrap_angle(x_out[angle])
    # a = (I - K) P
    for i in range(n):
        for j in range(n):
            acc = p[i, j]
            for m in range(n):
                acc -= k[i, m] * p[m, j]
            a[i, j] = acc
    # s = K R (reusing the buffer)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += k[i, m] * r[m, j]
            s[i, j] = acc
    for i in range(n):
        for j in range(n):
            acc = a[i, j]
            for m in range(n):
                acc -= a[i, m] * k[j, m]
                acc += s[i, m] * k[j, m]
            p_out[i, j] = acc
    symmetrize(p_out)
    return nis, True
