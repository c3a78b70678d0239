"""Measurement models, their noise and faults, and the random streams behind them.

Two sensors: a velocity sensor (encoders / IMU) reading z = [v, ω] and a pose sensor
(GPS / motion capture) reading z = [x, y, θ]; each has its own noise, rate, dropouts,
outliers and latency.  Plant process noise is a random acceleration [a_v, a_ω] drawn
each step and held over it.

Randomness: every noise source draws from its own stream, NumPy's PCG64 seeded by
``SeedSequence(seed, spawn_key=(source, part))`` with a fixed key per source (:data:`STREAMS`),
so adding, removing or re-tuning one sensor never changes another's draws, and the draws do
not depend on how many robots or threads run.  The compiled loop seeds the streams itself
(:func:`seed_noise`, ``neurotrack.rng``) and draws each step's numbers as it takes the step
(:func:`draw_normals`, :func:`draw_uniforms`): no Python object and no array of draws per
run.  :func:`draw_noise` draws the same numbers with NumPy's ``Generator`` objects
(:func:`noise_generators`), one row per step: the definition the loop's draws are tested
against, and the draws a test or a FilterPy loop rebuilds a run from.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from neurotrack.control.tracking_error import wrap_angle
from neurotrack.rng import next_double, seed_streams, standard_normal

PROCESS, TWIST, POSE, INITIAL, JITTER, WHEELS = 0, 1, 2, 3, 4, 5
"""Fixed stream keys of the noise sources (WHEELS: the encoders + gyro sensor,
``neurotrack.wheel_sensors``)."""

STREAMS = np.array(
    [
        [PROCESS, 0],
        [TWIST, 0],
        [POSE, 0],
        [TWIST, 1],
        [POSE, 1],
        [INITIAL, 0],
        [JITTER, 0],
        [WHEELS, 0],
        [WHEELS, 1],
        [WHEELS, 2],
        [WHEELS, 3],
        [WHEELS, 4],
    ],
    dtype=np.int64,
)
"""The (source, part) spawn key of each stream of a run, in the order of the ``S_…`` rows
and of :func:`noise_generators`."""

(
    S_PROCESS, S_TWIST, S_POSE, S_TWIST_FAULTS, S_POSE_FAULTS, S_INITIAL, S_JITTER,
    S_WHEEL, S_WHEEL_FAULTS, S_BIAS_WALK, S_BIAS0, S_WHEEL_PHASE,
) = range(12)  # fmt: skip
"""Rows of a run's stream states (:func:`seed_noise`): process accelerations, twist noise,
pose noise, twist faults, pose faults, initial-estimate error, latency jitter, wheel noise,
wheel faults, gyro bias walk, initial gyro bias, encoder phases."""


class SensorParams(NamedTuple):
    """One sensor's settings, as read by :func:`sensor_reading`.

    Scalars only: a NamedTuple holding an array costs a reference-count round trip on
    every access inside the compiled loop.

    Attributes
    ----------
    std0, std1, std2 : float
        Noise standard deviation per component (0 when noise is off; std2 unused by the
        2-component twist sensor).
    period : int
        Steps between readings (a reading is taken at steps k with k % period == 0).
    dropout : float
        Probability that a reading is lost.
    outlier_probability : float
        Probability that a reading is an outlier.
    outlier_size : float
        Outlier offset per component, in units of that component's σ (random sign).
    latency : int
        Steps between taking a reading and its arrival at the filter.
    angle : int
        Index of an angle component (wrapped to [-π, π)), or -1.
    jitter : int
        Most extra steps of latency: each reading's is uniform on {0, …, jitter}.
    """

    std0: float
    std1: float
    std2: float
    period: int
    dropout: float
    outlier_probability: float
    outlier_size: float
    latency: int
    angle: int
    jitter: int


class NoiseDraws(NamedTuple):
    """The randomness of one run drawn by NumPy, one row per step k = 0 … n_steps: the
    numbers the compiled loop draws step by step from the same streams.

    Attributes
    ----------
    process : ndarray, shape (T, 2)
        Standard normal draws for the process accelerations [a_v, a_ω].
    twist, pose : ndarray, shapes (T, 2), (T, 3)
        Standard normal draws for the sensor noise.
    twist_faults, pose_faults : ndarray, shapes (T, 4), (T, 5)
        Uniform [0, 1) draws: column 0 decides a dropout, column 1 an outlier, the rest
        the outlier's sign per component.
    initial : ndarray, shape (5,)
        Standard normal draws for the initial estimate's error [x, y, θ, v, ω].
    jitter : ndarray, shape (T, 2) or (0, 2)
        Uniform [0, 1) draws for the latency jitter of the twist and the pose readings, by
        stamp; none when neither sensor has jitter.
    wheel : ndarray, shape (T, 3) or (0, 3)
        Standard normal draws of the encoders + gyro sensor by step: the slip of the right
        and left wheel, the gyro's white noise; none (0 rows, as for the two below) unless
        ``sensors.twist_kind = "encoders_gyro"``.
    wheel_faults : ndarray, shape (T, 5) or (0, 5)
        Uniform draws of that sensor: dropout, outlier, the outlier's sign per component.
    bias_walk : ndarray, shape (T, 1) or (0, 1)
        Standard normal draws of the gyro bias's random-walk steps.
    bias0 : ndarray, shape (1,)
        Standard normal draw of the initial gyro bias.
    wheel_phase : ndarray, shape (2,)
        Uniform draws of the wheels' initial angles, in ticks.
    """

    process: np.ndarray
    twist: np.ndarray
    pose: np.ndarray
    twist_faults: np.ndarray
    pose_faults: np.ndarray
    initial: np.ndarray
    jitter: np.ndarray
    wheel: np.ndarray
    wheel_faults: np.ndarray
    bias_walk: np.ndarray
    bias0: np.ndarray
    wheel_phase: np.ndarray


def noise_generators(seed: int) -> tuple:
    """The run's random generators, one per noise source, from the scenario's one seed.

    Returns
    -------
    tuple of numpy.random.Generator
        (process, twist noise, pose noise, twist faults, pose faults, initial estimate,
        latency jitter, wheel noise, wheel faults, gyro bias walk, initial gyro bias,
        encoder phases), seeded by ``SeedSequence(seed, spawn_key=(source, part))`` with the
        keys of :data:`STREAMS`.
    """
    return tuple(
        np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(a), int(b))))
        for a, b in STREAMS
    )


@njit(cache=True, forceinline=False)
def seed_noise(seed):
    """A run's streams, seeded in compiled code from its seed.

    Parameters
    ----------
    seed : int
        ``sim.seed``, 0 <= seed < 2**62.

    Returns
    -------
    ndarray of uint64, shape (len(STREAMS), 4)
        Row s is the PCG64 state of ``noise_generators(seed)[s]`` (``neurotrack.rng``); the
        draws advance it in place.
    """
    states = np.empty((STREAMS.shape[0], 4), dtype=np.uint64)
    seed_streams(seed, STREAMS, states)
    return states


@njit("void(uint64[:, ::1], int64, float64[:, ::1])", cache=True, forceinline=True)
def draw_normals(states, s, out):
    """Fill row 0 of ``out`` (shape (1, d)) with the next d standard normals of stream s:
    a step's row of ``Generator.standard_normal((T, d))``."""
    for i in range(out.shape[1]):
        out[0, i] = standard_normal(states, s)


@njit("void(uint64[:, ::1], int64, float64[:, ::1])", cache=True, forceinline=True)
def draw_uniforms(states, s, out):
    """Fill row 0 of ``out`` (shape (1, d)) with the next d uniform [0, 1) draws of stream
    s: a step's row of ``Generator.random((T, d))``."""
    for i in range(out.shape[1]):
        out[0, i] = next_double(states, s)


@njit(cache=True, forceinline=False)
def draw_noise(generators, n_rows, jitter=False, wheels=False):
    """Draw every random number of a run with NumPy's generators, one row per step.

    The reference the loop's own draws (:func:`seed_noise`) are tested against, and the
    draws a test or the FilterPy benchmark loop rebuilds a run from.

    Parameters
    ----------
    generators : tuple of numpy.random.Generator
        From :func:`noise_generators`.
    n_rows : int
        Number of steps + 1.
    jitter : bool
        Draw the latency jitter (a sensor has some).
    wheels : bool
        Draw the encoders + gyro sensor's per-step numbers (it is the twist sensor).

    Returns
    -------
    NoiseDraws
        Each block is a prefix-stable stream: a longer run starts with the same draws.
    """
    return NoiseDraws(
        generators[0].standard_normal((n_rows, 2)),
        generators[1].standard_normal((n_rows, 2)),
        generators[2].standard_normal((n_rows, 3)),
        generators[3].random((n_rows, 4)),
        generators[4].random((n_rows, 5)),
        generators[5].standard_normal(5),
        generators[6].random((n_rows if jitter else 0, 2)),
        generators[7].standard_normal((n_rows if wheels else 0, 3)),
        generators[8].random((n_rows if wheels else 0, 5)),
        generators[9].standard_normal((n_rows if wheels else 0, 1)),
        generators[10].standard_normal(1),
        generators[11].random(2),
    )


@njit(cache=True, forceinline=True)
def sensor_reading(states, row, col, params, normal, faults, j, out):
    """One sensor reading of a true value: noise, dropout and outlier.

    z = truth + σ ⊙ n, with n the reading's standard normal draws; lost with probability
    ``dropout``; with probability ``outlier_probability`` each component is moved by
    ±``outlier_size``·σ (sign from the fault draws).  The angle component is wrapped.
    The arrays are indexed in place rather than sliced: this runs at every step.

    Parameters
    ----------
    states : ndarray, shape (R, 5)
        True states [x, y, θ, v, ω] by row.
    row, col : int
        The true value is ``states[row, col:col + d]``.
    params : SensorParams
    normal : ndarray, shape (T, d)
        Standard normal draws by reading index.
    faults : ndarray, shape (T, 2 + d)
        Uniform draws by reading index.
    j : int
        Index of the reading (the step at which it was taken).
    out : ndarray, shape (d,)
        Receives the reading.

    Returns
    -------
    bool
        False if the reading was lost (``out`` is then undefined).
    """
    if faults[j, 0] < params.dropout:
        return False
    outlier = faults[j, 1] < params.outlier_probability
    for i in range(out.shape[0]):
        sd = params.std0 if i == 0 else (params.std1 if i == 1 else params.std2)
        z = states[row, col + i] + sd * normal[j, i]
        if outlier:
            sign = 1.0 if faults[j, 2 + i] < 0.5 else -1.0
            z += sign * params.outlier_size * sd
        out[i] = z
    if params.angle >= 0:
        out[params.angle] = wrap_angle(out[params.angle])
    return True
