"""Wheel encoders and a gyro: the alternative twist sensor (``sensors.twist_kind``).

Instead of a noisy [v, ω], the robot reads each wheel's encoder and a yaw-rate gyro:

- the true wheel angles φ_R, φ_L (rad) are the integral of the true wheel speeds
  (v ± l ω)/r, accumulated in the loop with the trapezoid rule over each step (the true
  [v, ω] at the two ends of the step); they are not plant state;
- an encoder counts whole ticks: its angle is quantised to Δ = 2π/ticks (floor), and its
  wheel-speed reading is the difference of the quantised angles of two readings over the
  reading period T, ω̃ = (⌊φ̃_j/Δ⌋ - ⌊φ̃_{j-P}/Δ⌋) Δ / T;
- wheel slip (optional): the encoder's angle moves by the wheel's rotation times
  (1 + σ_s n) over each reading period (n standard normal, one per wheel and reading), so
  the counted rotation is off by a random relative error of std σ_s;
- the gyro reads g = ω + b + σ_g n, with σ_g = N/√T from the noise density N (rad/s/√Hz):
  the reading is the mean rate over its period; the bias b is a random walk,
  b_{k+1} = b_k + σ_b √dt n_k (σ_b in rad/s/√s), starting from b_0 ~ N(0, σ_b0²).

The first reading (step 0) has no previous angle to difference: it only starts the
encoders, so the first wheel reading reaches the filter one period later.  Rate, dropout,
outliers, latency and its jitter are the twist sensor's settings (``sensors.twist_*``):
a reading waits in the twist sensor's buffer (``neurotrack.estimation.timing``) like a
[v, ω] reading, holding (ω̃_R, ω̃_L, g) in place of (v, ω).

When it is taken, the robot's computer moves the encoders' mean speeds to the end of their
period with the acceleration its commanded torque implies
(``neurotrack.estimation.wheel_kf.encoder_to_end``); that is the reading the filters get
and the one the log's z_v, z_omega show as [v, ω].

Randomness: five new streams, ``SeedSequence(seed, spawn_key=(WHEELS, part))`` (see
``neurotrack.sensors``), so the draws of every other source are those of a run without
this sensor.
"""

from __future__ import annotations

import math

from numba import njit

from neurotrack.estimation.timing import B_STATE, B_VALUE, EMPTY, ring, send
from neurotrack.estimation.wheel_kf import encoder_to_end
from neurotrack.params import ENCODERS_GYRO, TWIST_READING, WheelSensor, wheels_off

__all__ = ["ENCODERS_GYRO", "TWIST_READING", "WheelSensor", "wheels_off"]

WHEEL_STATE = 12
"""Length of the loop's wheel-sensor state (see :func:`wheels_start`)."""

# Indices into the wheel-sensor state of the loop.
_PHI_R, _PHI_L, _V_PREV, _W_PREV, _ENC_R, _ENC_L = 0, 1, 2, 3, 4, 5
_PHI_R_READ, _PHI_L_READ, _BIAS, _COUNT_R, _COUNT_L = 6, 7, 8, 9, 10


@njit(cache=True, forceinline=True)
def wheel_speeds(v, w, radius, half_track):
    """Wheel speeds (ω_R, ω_L) = ((v + l ω)/r, (v - l ω)/r), rad/s."""
    return (v + half_track * w) / radius, (v - half_track * w) / radius


@njit(cache=True, forceinline=False)
def wheels_start(state, v, w, bias0, phase, sensor):
    """Start the sensor's state at t = 0.

    Parameters
    ----------
    state : ndarray, shape (WHEEL_STATE,)
        Receives [φ_R, φ_L, v, ω at the last step, encoder angles φ̃_R, φ̃_L, φ_R, φ_L at
        the last reading, bias b, counts at the last reading (R, L), unused].
    v, w : float
        True [v, ω] at t = 0.
    bias0 : float
        Standard normal draw of the initial bias.
    phase : ndarray, shape (2,)
        Uniform [0, 1) draws: the wheels' initial angles in ticks (a fraction of one).
    sensor : WheelSensor
    """
    for i in range(state.shape[0]):
        state[i] = 0.0
    d = sensor.resolution
    state[_PHI_R] = sensor.draw_phase * phase[0] * d
    state[_PHI_L] = sensor.draw_phase * phase[1] * d
    state[_V_PREV] = v
    state[_W_PREV] = w
    state[_ENC_R] = state[_PHI_R]
    state[_ENC_L] = state[_PHI_L]
    state[_PHI_R_READ] = state[_PHI_R]
    state[_PHI_L_READ] = state[_PHI_L]
    state[_BIAS] = sensor.bias0_std * bias0


@njit(cache=True, forceinline=False)
def wheels_advance(state, v, w, dt, walk, sensor):
    """Move the true wheel angles and the gyro bias on by one step, to the true [v, ω].

    φ += dt (ω_wheel(k-1) + ω_wheel(k)) / 2 per wheel (trapezoid), b += σ_b √dt · walk.

    Parameters
    ----------
    state : ndarray, shape (WHEEL_STATE,)
    v, w : float
        True [v, ω] at the new step.
    dt : float
        Step, s.
    walk : float
        Standard normal draw of the bias step (the step just ended).
    sensor : WheelSensor
    """
    r, l = sensor.radius, sensor.half_track
    r0, l0 = wheel_speeds(state[_V_PREV], state[_W_PREV], r, l)
    r1, l1 = wheel_speeds(v, w, r, l)
    state[_PHI_R] += 0.5 * dt * (r0 + r1)
    state[_PHI_L] += 0.5 * dt * (l0 + l1)
    state[_V_PREV] = v
    state[_W_PREV] = w
    state[_BIAS] += sensor.bias_step_std * walk


@njit(cache=True, forceinline=False)
def wheels_read(state, w, slip, gyro, first, sensor, out):
    """Take a reading: count the encoders since the last reading and read the gyro.

    Parameters
    ----------
    state : ndarray, shape (WHEEL_STATE,)
        Updated: the encoder angles and counts move on to this reading.
    w : float
        True ω now, rad/s.
    slip : tuple of 2 float
        Standard normal draws of the wheels' slip for this reading.
    gyro : float
        Standard normal draw of the gyro's white noise.
    first : bool
        The run's first reading: it only starts the counts (``out`` undefined).
    sensor : WheelSensor
    out : ndarray, shape (3,)
        Receives (ω̃_R, ω̃_L, g), rad/s.

    Returns
    -------
    bool
        Whether ``out`` holds a reading (False for the first one).
    """
    d = sensor.resolution
    for i in range(2):
        phi = state[_PHI_R + i]
        turned = phi - state[_PHI_R_READ + i]
        state[_PHI_R_READ + i] = phi
        state[_ENC_R + i] += turned * (1.0 + sensor.slip_std * slip[i])
        count = math.floor(state[_ENC_R + i] / d)
        out[i] = (count - state[_COUNT_R + i]) * d / sensor.read_time
        state[_COUNT_R + i] = count
    out[2] = w + state[_BIAS] + sensor.gyro_std * gyro
    return not first


@njit(cache=True, forceinline=True)
def wheel_faults(sensor, faults, j, z):
    """Dropout and outlier of the wheel reading taken at step j (in place in ``z``).

    Parameters
    ----------
    sensor : WheelSensor
    faults : ndarray, shape (T, 5)
        Uniform draws by step: dropout, outlier, the outlier's sign per component.
    j : int
        The step the reading was taken at.
    z : ndarray, shape (3,)

    Returns
    -------
    bool
        False if the reading was lost.
    """
    if faults[j, 0] < sensor.dropout:
        return False
    if faults[j, 1] < sensor.outlier_probability:
        for i in range(3):
            sd = math.sqrt(sensor.quant_var) if i < 2 else math.sqrt(sensor.filter_gyro_var)
            sign = 1.0 if faults[j, 2 + i] < 0.5 else -1.0
            z[i] += sign * sensor.outlier_size * sd
    return True


@njit(cache=True, forceinline=False)
def take_wheel_reading(buf, k, params, sensor, state, w, draws, b, tau, dt, jitter, j):
    """Take the wheel reading of step k, if one is due, and put it in the twist buffer.

    The counterpart of ``neurotrack.estimation.timing.take_reading`` for this sensor: the
    encoders are counted and the gyro read (:func:`wheels_read`), the reading is moved to
    the period's end with the torque (``encoder_to_end``), lost or moved by an outlier
    (:func:`wheel_faults`), and waits ``latency + jitter`` steps.

    Parameters
    ----------
    buf : ndarray, shape (B, BUFFER_WIDTH)
        The twist sensor's buffer; row ``k % B`` is overwritten.
    k : int
        The step, and the reading's stamp.
    params : SensorParams
        The twist sensor's (period, latency, jitter).
    sensor : WheelSensor
    state : ndarray, shape (WHEEL_STATE,)
        The sensor's truth, at step k (:func:`wheels_advance` has run).
    w : float
        True ω at k, rad/s.
    draws : tuple of ndarray
        (normal (R, 3), faults (R, 5)) of ``neurotrack.sensors.NoiseDraws``.
    b, tau : ndarray
        The KF's B Δt (2, 2) and the torques over the step before k, N·m.
    dt : float
        Step, s.
    jitter : ndarray, shape (R,) or (0,)
        Uniform [0, 1) draws for the latency jitter.
    j : int
        The row of the draws for this reading (as for ``timing.take_reading``).

    Returns
    -------
    bool
        A reading was taken (False between readings, for the first one and a lost one).
    """
    if k % sensor.period != 0:
        return False
    normal, faults = draws
    row = buf[ring(k, buf.shape[0])]
    row[B_STATE] = EMPTY
    z = row[B_VALUE : B_VALUE + 3]
    if not wheels_read(state, w, (normal[j, 0], normal[j, 1]), normal[j, 2], k == 0, sensor, z):
        return False
    encoder_to_end(z, b, tau, dt, sensor.read_time, sensor.radius, sensor.half_track, z)
    if not wheel_faults(sensor, faults, j, z):
        return False
    send(row, k, params, jitter, j)
    return True
