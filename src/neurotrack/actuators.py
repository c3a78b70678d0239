"""The shared actuator model between the torque command and the wheels (issue 11, item 4).

At step k the torque law's command u = τ_cmd,k of each wheel passes, in this order,

1. a dead-band δ (continuous dead-zone),
2. a gain g (torque-constant or supply-voltage error),
3. a transport delay of d whole steps,
4. a first-order lag τ_m (motor/driver time constant), applied as its exact mean over the step,
5. the torque limit τ_lim intersected with a DC-motor torque-speed envelope (no-load wheel
   speed φ̇₀),

and the result is held over [t_k, t_{k+1}).  The same parameters apply to both wheels.  Each
element is a small compiled function with its state passed in (the ring buffer and the lag
state are the caller's arrays, updated in place); none keeps hidden state.  With every element
off (:func:`actuator_off`) :func:`actuate` returns exactly
:func:`neurotrack.model.saturate_torques`, bit for bit: each element's "off" value is a branch
that returns its input unchanged.

Array layouts: the delay buffer is ``(d + 1, 2)`` with columns [τ_R, τ_L] in N·m; the lag state
is ``(2,)`` = [y_R, y_L], the lag output at t_k in N·m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit


class Actuator(NamedTuple):
    """Parameters of the actuator chain, the same for each wheel.

    Attributes
    ----------
    dead_band : float
        δ ≥ 0, N·m; commands with |u| ≤ δ give no torque; 0 for none.
    gain : float
        g > 0, dimensionless; 1 for none.
    delay_steps : int
        d ≥ 0, transport delay in whole steps (delay / dt); 0 for none.
    time_constant : float
        τ_m ≥ 0, s, of the first-order lag; 0 for none.
    torque_limit : float
        τ_lim, per-wheel stall torque and saturation |τ| ≤ τ_lim, N·m; ``inf`` for none.
    wheel_speed_limit : float
        φ̇₀ > 0, no-load wheel speed of the torque-speed envelope, rad/s; ``inf`` for none.
        A finite φ̇₀ needs a finite τ_lim.
    """

    dead_band: float
    gain: float
    delay_steps: int
    time_constant: float
    torque_limit: float
    wheel_speed_limit: float


def actuator_off(torque_limit: float) -> Actuator:
    """The identity chain: only today's torque limit ``torque_limit`` (N·m) acts."""
    return Actuator(0.0, 1.0, 0, 0.0, torque_limit, math.inf)


@njit(cache=True, forceinline=False)
def actuator_on(act):
    """Whether any element of the chain differs from :func:`actuator_off` (the limit aside)."""
    return (
        act.dead_band > 0.0
        or act.gain != 1.0
        or act.delay_steps > 0
        or act.time_constant > 0.0
        or math.isfinite(act.wheel_speed_limit)
    )


@njit(cache=True, forceinline=False)
def dead_band(u, width):
    """Continuous dead-zone: 0 if |u| ≤ δ, else u − δ·sign u (N·m); δ = 0 returns u itself."""
    if width == 0.0:
        return u
    if abs(u) <= width:
        return 0.0
    return u - width if u > 0.0 else u + width


@njit(cache=True, forceinline=False)
def apply_gain(u, gain):
    """g·u (N·m); g = 1 returns u itself."""
    if gain == 1.0:
        return u
    return gain * u


@njit(cache=True, forceinline=False)
def delay_push(buffer, k, u_r, u_l):
    """Transport delay of d = ``buffer.shape[0] - 1`` steps on a ring buffer.

    Step k writes its input to slot k mod (d + 1) and reads slot (k + 1) mod (d + 1), which was
    last written at step k − d: the output is u_{k−d}.  The buffer starts at zero, so the first d
    steps (k < d) give 0; d = 0 reads what was just written.

    Parameters
    ----------
    buffer : ndarray, shape (d + 1, 2)
        Ring buffer of [u_R, u_L], N·m, zero at k = 0; updated in place.
    k : int
        Step index, k ≥ 0, increasing by one per call.
    u_r, u_l : float
        Inputs at step k, N·m.

    Returns
    -------
    tuple of 2 float
        (u_R,k−d, u_L,k−d), N·m.
    """
    n = buffer.shape[0]
    w = k % n
    buffer[w, 0] = u_r
    buffer[w, 1] = u_l
    r = (k + 1) % n
    return buffer[r, 0], buffer[r, 1]


@njit(cache=True, forceinline=False)
def first_order_lag(y, u, dt, tau):
    """First-order lag τ_m ẏ = u − y with u held over one step, solved exactly.

    y(t_k + s) = u + (y_k − u) e^{−s/τ}; its mean over the step is u + (y_k − u) β with
    β = (τ/dt)(1 − e^{−dt/τ}), and y_{k+1} = u + (y_k − u) e^{−dt/τ}.  Applying the mean gives
    the exact impulse of the lagged torque over the step.

    Parameters
    ----------
    y : float
        Lag output at t_k, N·m.
    u : float
        Input held over [t_k, t_{k+1}), N·m.
    dt : float
        Step, s.
    tau : float
        Time constant τ_m, s; 0 for none, which returns (u, u).

    Returns
    -------
    tuple of 2 float
        (mean over the step, y_{k+1}), N·m.
    """
    if tau == 0.0:
        return u, u
    x = dt / tau
    beta = -math.expm1(-x) / x  # (1 − e^{−x})/x without cancellation for small dt/τ
    e = y - u
    return u + e * beta, u + e * math.exp(-x)


@njit(cache=True, forceinline=False)
def speed_envelope(u, wheel_rate, torque_limit, speed_limit):
    """Torque limit intersected with the DC-motor torque-speed line of one wheel.

    τ_hi = τ_lim·clip(1 − φ̇/φ̇₀, 0, 1), τ_lo = −τ_lim·clip(1 + φ̇/φ̇₀, 0, 1), and the output is
    u clipped to [τ_lo, τ_hi]: at |φ̇| ≥ φ̇₀ no torque in the speed-increasing sense, braking
    stays available.  φ̇₀ = inf is exactly today's clip to [−τ_lim, τ_lim]
    (:func:`neurotrack.model.saturate_torques`).

    Parameters
    ----------
    u : float
        Torque command, N·m.
    wheel_rate : float
        φ̇ of this wheel at t_k, rad/s (positive drives the robot forward).
    torque_limit : float
        τ_lim, N·m.
    speed_limit : float
        φ̇₀, no-load wheel speed, rad/s; ``inf`` for none.

    Returns
    -------
    float
        Applied torque, N·m.
    """
    if speed_limit == math.inf:
        return min(max(u, -torque_limit), torque_limit)
    ratio = wheel_rate / speed_limit
    hi_share = min(max(1.0 - ratio, 0.0), 1.0)
    lo_share = min(max(1.0 + ratio, 0.0), 1.0)
    # A zero share is zero torque even when τ_lim is infinite (inf·0 would be NaN).
    hi = torque_limit * hi_share if hi_share > 0.0 else 0.0
    lo = -torque_limit * lo_share if lo_share > 0.0 else 0.0
    return min(max(u, lo), hi)


@njit(cache=True, forceinline=False)
def actuate(act, delay, lag, k, tau_r, tau_l, wheel_rate_r, wheel_rate_l, dt):
    """Applied wheel torques of step k: dead-band → gain → delay → lag → limit/envelope.

    Parameters
    ----------
    act : Actuator
    delay : ndarray, shape (act.delay_steps + 1, 2)
        Delay ring buffer (see :func:`delay_push`), zero at k = 0; updated in place.
    lag : ndarray, shape (2,)
        Lag outputs [y_R, y_L] at t_k, N·m, zero at k = 0; updated in place to t_{k+1}.
    k : int
        Step index.
    tau_r, tau_l : float
        Torque law output of step k, N·m.
    wheel_rate_r, wheel_rate_l : float
        Wheel speeds φ̇_R = (v + lω)/r, φ̇_L = (v − lω)/r at t_k, rad/s.
    dt : float
        Step, s.

    Returns
    -------
    tuple (float, float, bool)
        (τ_R, τ_L) applied over [t_k, t_{k+1}) in N·m, and ``saturated``: whether the
        limit/envelope changed either wheel.
    """
    u_r = apply_gain(dead_band(tau_r, act.dead_band), act.gain)
    u_l = apply_gain(dead_band(tau_l, act.dead_band), act.gain)
    u_r, u_l = delay_push(delay, k, u_r, u_l)
    u_r, y_r = first_order_lag(lag[0], u_r, dt, act.time_constant)
    u_l, y_l = first_order_lag(lag[1], u_l, dt, act.time_constant)
    lag[0] = y_r
    lag[1] = y_l
    out_r = speed_envelope(u_r, wheel_rate_r, act.torque_limit, act.wheel_speed_limit)
    out_l = speed_envelope(u_l, wheel_rate_l, act.torque_limit, act.wheel_speed_limit)
    return out_r, out_l, out_r != u_r or out_l != u_l
