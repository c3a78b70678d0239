"""Extended Kalman filter on the pose, the baseline the UKF is compared with.

Same models as the UKF: the unicycle stepped by ``estimator.motion_model`` (the report's
Euler step (43) or an exact arc, ``neurotrack.estimation.pose_model``) with the velocity
filter's [v̂, ω̂] as input, and a direct pose measurement (44).  Predict: x⁻ = f(x, u),
P⁻ = F P Fᵀ + Q with F = ∂f/∂p; update:
:func:`neurotrack.estimation.kalman.identity_update` (H = I).
"""

from __future__ import annotations

from numba import njit

from neurotrack.estimation.pose_model import pose_motion, pose_motion_jacobian


@njit(cache=True, forceinline=False)
def ekf_predict(x, p, v, omega, dt, model, q, x_out, p_out, work):
    """EKF prediction through the motion model (43 or an arc).

    Parameters
    ----------
    x, p : ndarray, shapes (3,), (3, 3)
        Posterior at step k.
    v, omega : float
        The model's input (``pose_model.motion_input``), m/s, rad/s.
    dt : float
        Step, s.
    model : int
        ``MOTION_*`` code of the motion model.
    q : ndarray, shape (3, 3)
        Process noise covariance per step.
    x_out, p_out : ndarray
        Receive the prior at k + 1 (must not alias ``x``, ``p``).
    work : ndarray, shape (2, 3, 3)
        Scratch space.
    """
    f, fp = work[0], work[1]
    # x read once: read again after the Jacobian's stores into f, which LLVM cannot tell
    # from x, θ would be a new value and its sine and cosine new calls.
    x0, y0, theta = x[0], x[1], x[2]
    pose_motion_jacobian(theta, v, omega, dt, model, f)
    x_out[0], x_out[1], x_out[2] = pose_motion(x0, y0, theta, v, omega, dt, model)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += f[i, m] * p[m, j]
            fp[i, j] = acc
    for i in range(3):
        for j in range(3):
            acc = q[i, j]
            for m in range(3):
                acc += fp[i, m] * f[j, m]
            p_out[i, j] = acc
