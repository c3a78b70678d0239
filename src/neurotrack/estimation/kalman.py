"""Linear Kalman filter on the twist V = [v, ω], report eqs. (3)-(7) and (37)-(42) corrected.

Process model (38), (39) with the corrected input matrix (docs/theory.md §9, corrections 1-2):

    V_{k+1} = V_k + M̄⁻¹B̄ τ_k Δt + α_k,   M̄⁻¹B̄ = [[1/(m r), 1/(m r)], [l/(I r), -l/(I r)]]

Optionally (``estimator.kf_drag``, ``estimator.kf_caster_friction``; docs/theory.md §7) the
process model also has the drag the MuJoCo plant shows, :func:`kf_predict_drag`:

    V_{k+1} = V_k + M̄⁻¹B̄ τ_k Δt - Δt (D V_k + |τ_R + τ_L| K V_k / ‖(v, ℓ ω)‖
                                         + [c_t v ω², 0]) + α_k.

Measurement (40)-(42): z = V + β (H = I), a noisy encoder/IMU reading of the true twist.
The update keeps the covariance in Joseph form.  :func:`kf_update` is that update written
out for the 2×2 case (it runs at every step); :func:`identity_update` is the same update for
any small n, used by the EKF on the pose (which also measures its state directly).
"""

from __future__ import annotations

import math

from numba import njit

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.estimation.linalg import (
    copy_matrix,
    copy_vector,
    matmul,
    quadratic_form,
    spd_inverse,
    sub_matmul_t,
    symmetrize,
)


@njit(cache=True, forceinline=True)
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


@njit(cache=True, forceinline=True)
def kf_predict_drag(x, p, b, u, q, drag, friction, x_out, p_out):
    """KF prediction with a linear drag, a torque-loaded Coulomb friction and a turn drag.

    Mean (explicit Euler over the step, as the input term B u = M̄⁻¹B̄ τ Δt is):

        x⁻ = x + B u - D̃ x - c - [c̃_t v ω², 0],   c_i = s κ̃_i x_i / n,
        s = |u_R + u_L|,   n = √(v² + ℓ² ω²),

    with D̃ = D Δt, κ̃ = κ Δt and c̃_t = c_t Δt.  c is Coulomb friction at a caster ℓ from
    the axle whose normal load is proportional to the net wheel torque (the chassis'
    reaction torque, docs/theory.md §10): it has a constant magnitude along the direction
    of the caster's sliding, and is cut to x_i where it would reverse x_i within the step
    (c = 0 at n = 0).  c_t v ω² is the loss of forward speed to the side slip of a turn.
    Covariance P⁻ = A P Aᵀ + Q with the Jacobian of the mean, A = I - D̃ - G - T,
    G_ij = s κ̃_i (δ_ij - x_i w_j x_j / n²) / n, w = (1, ℓ²) (a row cut at x_i has
    G_i = e_i), T = [[c̃_t ω², 2 c̃_t v ω], [0, 0]].  With D̃ = 0, κ̃ = 0 and c̃_t = 0 this
    is :func:`kf_predict`, bit for bit.

    Parameters
    ----------
    x, p, b, u, q
        As for :func:`kf_predict`.
    drag : ndarray, shape (2, 2)
        D Δt, the linear drag over a step (D in 1/s), dimensionless.
    friction : ndarray, shape (4,)
        [κ_v Δt, κ_ω Δt, ℓ, c_t Δt]: the friction gains over a step (κ_v in m/s² per N·m
        of net torque, κ_ω in rad/s² per N·m), the caster's arm ℓ, m (> 0 when a gain
        is), and the turn drag over a step (c_t in s/rad²).
    x_out, p_out : ndarray
        Receive the prior at k + 1 (may alias ``x``, ``p``).
    """
    d00, d01, d10, d11 = drag[0, 0], drag[0, 1], drag[1, 0], drag[1, 1]
    k0, k1, arm, turn = friction[0], friction[1], friction[2], friction[3]
    linear = d00 != 0.0 or d01 != 0.0 or d10 != 0.0 or d11 != 0.0
    if not (linear or k0 != 0.0 or k1 != 0.0 or turn != 0.0):
        kf_predict(x, p, b, u, q, x_out, p_out)
        return
    v, w = x[0], x[1]
    a00, a01, a10, a11 = 1.0 - d00 - turn * w * w, -d01 - 2.0 * turn * v * w, -d10, 1.0 - d11
    c0, c1 = 0.0, 0.0
    s = abs(u[0] + u[1])
    n2 = v * v + arm * arm * w * w
    if s > 0.0 and n2 > 0.0:
        n = math.sqrt(n2)
        g0, g1 = s * k0 / n, s * k1 / n
        if g0 >= 1.0:
            c0 = v
            a00 -= 1.0
        else:
            c0 = g0 * v
            a00 -= g0 * (1.0 - v * v / n2)
            a01 += g0 * v * arm * arm * w / n2
        if g1 >= 1.0:
            c1 = w
            a11 -= 1.0
        else:
            c1 = g1 * w
            a10 += g1 * w * v / n2
            a11 -= g1 * (1.0 - arm * arm * w * w / n2)
    x_out[0] = v + (b[0, 0] * u[0] + b[0, 1] * u[1]) - (d00 * v + d01 * w) - c0 - turn * v * w * w
    x_out[1] = w + (b[1, 0] * u[0] + b[1, 1] * u[1]) - (d10 * v + d11 * w) - c1
    p00, p01, p11 = p[0, 0], 0.5 * (p[0, 1] + p[1, 0]), p[1, 1]
    # A P Aᵀ on scalars (P symmetric).
    ap00, ap01 = a00 * p00 + a01 * p01, a00 * p01 + a01 * p11
    ap10, ap11 = a10 * p00 + a11 * p01, a10 * p01 + a11 * p11
    m01 = ap00 * a10 + ap01 * a11
    m10 = ap10 * a00 + ap11 * a01
    p_out[0, 0] = ap00 * a00 + ap01 * a01 + q[0, 0]
    p_out[1, 1] = ap10 * a10 + ap11 * a11 + q[1, 1]
    p_out[0, 1] = 0.5 * (m01 + m10) + q[0, 1]
    p_out[1, 0] = 0.5 * (m01 + m10) + q[1, 0]


@njit(cache=True, forceinline=True)
def kf_update(x, p, z, r, gate, x_out, p_out):
    """KF update with a direct reading of [v, ω], report eqs. (5), (6), (40)-(42).

    The n = 2 case of :func:`identity_update`, written out on scalars: S = P + R,
    K = P S⁻¹, x₊ = x + K (z - x), P₊ = (I - K) P (I - K)ᵀ + K R Kᵀ.

    Parameters
    ----------
    x, p : ndarray, shapes (2,), (2, 2)
        Prior [v̂, ω̂] and covariance.
    z : ndarray, shape (2,)
        Reading [v, ω].
    r : ndarray, shape (2, 2)
        Measurement noise covariance.
    gate : float
        χ² gate on the NIS (``inf``: none).
    x_out, p_out : ndarray
        Receive the posterior (the prior when rejected); may alias ``x``, ``p``.

    Returns
    -------
    tuple
        (nis, accepted).
    """
    p00, p01, p11 = p[0, 0], 0.5 * (p[0, 1] + p[1, 0]), p[1, 1]
    r00, r01, r11 = r[0, 0], 0.5 * (r[0, 1] + r[1, 0]), r[1, 1]
    s00, s01, s11 = p00 + r00, p01 + r01, p11 + r11
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return math.nan, False
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    y0, y1 = z[0] - x[0], z[1] - x[1]
    nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i01 * y0 + i11 * y1)
    if nis > gate:
        x_out[0], x_out[1] = x[0], x[1]
        p_out[0, 0], p_out[0, 1], p_out[1, 0], p_out[1, 1] = p[0, 0], p[0, 1], p[1, 0], p[1, 1]
        return nis, False
    k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
    k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
    x_out[0] = x[0] + k00 * y0 + k01 * y1
    x_out[1] = x[1] + k10 * y0 + k11 * y1
    # Joseph form: A = I - K, P₊ = A P Aᵀ + K R Kᵀ.
    a00, a01, a10, a11 = 1.0 - k00, -k01, -k10, 1.0 - k11
    ap00, ap01 = a00 * p00 + a01 * p01, a00 * p01 + a01 * p11
    ap10, ap11 = a10 * p00 + a11 * p01, a10 * p01 + a11 * p11
    kr00, kr01 = k00 * r00 + k01 * r01, k00 * r01 + k01 * r11
    kr10, kr11 = k10 * r00 + k11 * r01, k10 * r01 + k11 * r11
    q00 = ap00 * a00 + ap01 * a01 + kr00 * k00 + kr01 * k01
    q01 = ap00 * a10 + ap01 * a11 + kr00 * k10 + kr01 * k11
    q10 = ap10 * a00 + ap11 * a01 + kr10 * k00 + kr11 * k01
    q11 = ap10 * a10 + ap11 * a11 + kr10 * k10 + kr11 * k11
    p_out[0, 0], p_out[1, 1] = q00, q11
    p_out[0, 1] = p_out[1, 0] = 0.5 * (q01 + q10)
    return nis, True


@njit(cache=True, forceinline=False)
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
        copy_vector(x_out, x)
        copy_matrix(p_out, p)
        return math.nan, False
    y = chol[0]  # the factor is spent: its first row holds the innovation
    for i in range(n):
        y[i] = z[i] - x[i]
    if angle >= 0:
        y[angle] = wrap_angle(y[angle])
    nis = quadratic_form(y, s_inv)
    if nis > gate:
        copy_vector(x_out, x)
        copy_matrix(p_out, p)
        return nis, False
    matmul(p, s_inv, k)
    for i in range(n):
        acc = x[i]
        for j in range(n):
            acc += k[i, j] * y[j]
        x_out[i] = acc
    if angle >= 0:
        x_out[angle] = wrap_angle(x_out[angle])
    # Joseph form with A = I - K: P₊ = A P Aᵀ + K R Kᵀ = A P - (A P) Kᵀ + (K R) Kᵀ.
    sub_matmul_t(p, k, p, a)  # A P = P - K P (P symmetric)
    matmul(k, r, s)  # K R
    sub_matmul_t(a, a, k, p_out)  # A P - (A P) Kᵀ
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += s[i, m] * k[j, m]
            p_out[i, j] += acc
    symmetrize(p_out)
    return nis, True
