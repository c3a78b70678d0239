"""The pose filters' process and measurement models, report eqs. (43), (44).

State p = [x, y, θ] (m, m, rad); input u = [v̂, ω̂] from the velocity filter (m/s, rad/s);
measurement z = [x, y, θ] + noise from a GPS / motion-capture pose sensor.

Three motion models over a step dt (``estimator.motion_model``, docs/theory.md §5):

- ``MOTION_EULER``, the report's (43): x₊ = x + v cos θ dt, y₊ = y + v sin θ dt,
  θ₊ = θ + ω dt, driven by the velocity filter's posterior at the start of the step;
- ``MOTION_ARC``: the exact solution of the unicycle for [v, ω] constant over the step
  (an arc of a circle), with a = ω dt,
  x₊ = x + v dt·sinc(a/2)·cos(θ + a/2), y₊ = y + v dt·sinc(a/2)·sin(θ + a/2), θ₊ = θ + a,
  sinc(h) = sin(h)/h (1 at h = 0, so the arc is exact as ω → 0, where it is the line);
- ``MOTION_ARC_TRAPEZOID``: the same arc, driven by the mean of the velocity filter's
  posterior at the start of the step and its prior at the end (:func:`motion_input`): under
  a constant acceleration over the step that mean is the exact mean velocity, and θ₊ exact.
"""

from __future__ import annotations

import math

from numba import njit

from neurotrack.params import MOTION_ARC_TRAPEZOID, MOTION_EULER

ANGLE = 2
"""Index of the angle component of the pose: means are circular, residuals wrapped."""

_SERIES = 0.1
"""|h| below which sinc(h) and its derivative are evaluated by their Taylor series, where the
quotients cancel: at 0.1 the series' first omitted terms are 3e-18 (sinc) and 1e-14 relative
(derivative), and the derivative's quotient loses about 3e-14 relative."""


@njit(cache=True, forceinline=True)
def sinc(h):
    """sin(h)/h and its derivative (cos h - sinc h)/h, exact at h = 0 (1 and 0)."""
    if abs(h) < _SERIES:
        h2 = h * h
        s = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)))
        ds = -h / 3.0 * (1.0 - h2 / 10.0 * (1.0 - h2 / 28.0 * (1.0 - h2 / 54.0)))
        return s, ds
    s = math.sin(h) / h
    return s, (math.cos(h) - s) / h


@njit(cache=True, forceinline=True)
def motion_input(model, v, omega, twist_prior):
    """The [v, ω] that drives the motion model over step k-1 → k.

    Parameters
    ----------
    model : int
        ``MOTION_*`` code.
    v, omega : float
        The velocity filter's posterior at k-1, m/s, rad/s.
    twist_prior : ndarray, shape (2,)
        Its prior at k (the posterior at k-1 without a velocity filter).

    Returns
    -------
    tuple of float
        (v, ω): the posterior at k-1, or with ``MOTION_ARC_TRAPEZOID`` its mean with the
        prior at k (the trapezoidal rule for the velocity over the step).
    """
    if model == MOTION_ARC_TRAPEZOID:
        return 0.5 * (v + twist_prior[0]), 0.5 * (omega + twist_prior[1])
    return v, omega


@njit(cache=True, forceinline=True)
def pose_motion(x, y, theta, v, omega, dt, model):
    """One step of the unicycle, the filters' process model f (see the module docstring).

    Euler (43): x₊ = x + v cos θ dt, y₊ = y + v sin θ dt, θ₊ = θ + ω dt; the arcs:
    x₊ = x + v dt sinc(ω dt/2) cos(θ + ω dt/2), likewise y₊ with sin, θ₊ = θ + ω dt
    (θ is not wrapped here; means and residuals wrap it).

    Parameters
    ----------
    x, y, theta : float
        Pose, m, m, rad.
    v, omega : float
        Input, m/s, rad/s.
    dt : float
        Step, s.
    model : int
        ``MOTION_*`` code (both arcs step the same way; they differ in their input).

    Returns
    -------
    tuple of float
        (x₊, y₊, θ₊) in m, m, rad.
    """
    if model == MOTION_EULER:
        return x + v * math.cos(theta) * dt, y + v * math.sin(theta) * dt, theta + omega * dt
    h = 0.5 * omega * dt
    d = v * dt * sinc(h)[0]
    return x + d * math.cos(theta + h), y + d * math.sin(theta + h), theta + omega * dt


@njit(cache=True, forceinline=True)
def pose_motion_jacobian(theta, v, omega, dt, model, out):
    """∂f/∂p of :func:`pose_motion` at (θ, v, ω), written into ``out`` (3×3), for the EKF.

    Euler: the θ column is [-v sin θ dt, v cos θ dt, 1]; the arcs: [-d sin φ, d cos φ, 1]
    with d = v dt sinc(ω dt/2) and φ = θ + ω dt/2.
    """
    if model == MOTION_EULER:
        dx, dy = -v * math.sin(theta) * dt, v * math.cos(theta) * dt
    else:
        h = 0.5 * omega * dt
        d = v * dt * sinc(h)[0]
        dx, dy = -d * math.sin(theta + h), d * math.cos(theta + h)
    out[0, 0], out[0, 1], out[0, 2] = 1.0, 0.0, dx
    out[1, 0], out[1, 1], out[1, 2] = 0.0, 1.0, dy
    out[2, 0], out[2, 1], out[2, 2] = 0.0, 0.0, 1.0


@njit(cache=True, forceinline=True)
def input_noise_cov(theta, v, omega, dt, model, q_input, q_floor, out):
    """Pose process noise from the velocity input's error, G diag(q) Gᵀ + Q_floor.

    The pose filter integrates the velocity estimate, so its per-step process noise is
    that estimate's error mapped through the motion model: G = ∂f/∂u / dt and
    q = [q_v, q_ω] the error's variance per step (m², rad²).  See
    :func:`neurotrack.estimation.noise_model.input_error_rates` for the default q.

    Euler (43): G = [[cos θ, 0], [sin θ, 0], [0, 1]].  The arcs, with h = ω dt/2,
    φ = θ + h, s = sinc h, s' its derivative:
    G = [[s cos φ, (v dt/2)(s' cos φ - s sin φ)], [s sin φ, (v dt/2)(s' sin φ + s cos φ)], [0, 1]].

    Parameters
    ----------
    theta : float
        Heading estimate, rad.
    v, omega : float
        The model's input (:func:`motion_input`), m/s, rad/s; unused by Euler.
    dt : float
        Step, s.
    model : int
        ``MOTION_*`` code.
    q_input : ndarray, shape (2,)
        [q_v, q_ω] per step, m², rad².
    q_floor : ndarray, shape (3, 3)
        Added constant covariance.
    out : ndarray, shape (3, 3)
        Receives Q_k.
    """
    qv, qw = q_input[0], q_input[1]
    if model == MOTION_EULER:
        c, s = math.cos(theta), math.sin(theta)
        out[0, 0] = qv * c * c + q_floor[0, 0]
        out[0, 1] = qv * c * s + q_floor[0, 1]
        out[1, 0] = qv * c * s + q_floor[1, 0]
        out[1, 1] = qv * s * s + q_floor[1, 1]
        out[0, 2] = q_floor[0, 2]
        out[2, 0] = q_floor[2, 0]
        out[1, 2] = q_floor[1, 2]
        out[2, 1] = q_floor[2, 1]
        out[2, 2] = qw + q_floor[2, 2]
        return
    h = 0.5 * omega * dt
    sc, dsc = sinc(h)
    c, s = math.cos(theta + h), math.sin(theta + h)
    half = 0.5 * v * dt
    g00, g10 = sc * c, sc * s
    g01, g11 = half * (dsc * c - sc * s), half * (dsc * s + sc * c)
    out[0, 0] = qv * g00 * g00 + qw * g01 * g01 + q_floor[0, 0]
    out[0, 1] = qv * g00 * g10 + qw * g01 * g11 + q_floor[0, 1]
    out[1, 0] = qv * g00 * g10 + qw * g01 * g11 + q_floor[1, 0]
    out[1, 1] = qv * g10 * g10 + qw * g11 * g11 + q_floor[1, 1]
    out[0, 2] = qw * g01 + q_floor[0, 2]
    out[2, 0] = qw * g01 + q_floor[2, 0]
    out[1, 2] = qw * g11 + q_floor[1, 2]
    out[2, 1] = qw * g11 + q_floor[2, 1]
    out[2, 2] = qw + q_floor[2, 2]
