"""The loop's random streams are NumPy's: each run's streams, seeded in compiled code, hold
the states of the ``Generator`` objects of ``noise_generators`` and give their numbers row by
row, in the order ``draw_noise`` draws them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.scenario import SEED_LIMIT, load_scenario
from neurotrack.sensors import (
    S_POSE,
    S_POSE_FAULTS,
    S_PROCESS,
    STREAMS,
    draw_noise,
    draw_normals,
    draw_uniforms,
    noise_generators,
    seed_noise,
)
from neurotrack.simulate import simulate


def _state(generator) -> tuple[int, int]:
    state = generator.bit_generator.state["state"]
    return int(state["state"]), int(state["inc"])


@settings(max_examples=25)
@given(st.integers(0, SEED_LIMIT - 1))
def test_each_stream_is_seeded_as_its_generator(seed):
    states = seed_noise(seed)
    generators = noise_generators(seed)
    assert states.shape == (len(STREAMS), 4) == (len(generators), 4)
    for row, generator in zip(states, generators, strict=True):
        hi, lo, inc_hi, inc_lo = (int(x) for x in row)
        assert ((hi << 64) | lo, (inc_hi << 64) | inc_lo) == _state(generator)


def test_step_draws_are_the_rows_of_draw_noise():
    seed, n = 12345, 200
    reference = draw_noise(noise_generators(seed), n)
    states = seed_noise(seed)
    process, pose, faults = np.empty((1, 2)), np.empty((1, 3)), np.empty((1, 5))
    for k in range(n):
        draw_normals(states, S_PROCESS, process)
        draw_normals(states, S_POSE, pose)
        draw_uniforms(states, S_POSE_FAULTS, faults)
        assert np.array_equal(process[0], reference.process[k])
        assert np.array_equal(pose[0], reference.pose[k])
        assert np.array_equal(faults[0], reference.pose_faults[k])


@pytest.mark.parametrize("preset", ["report", "encoders"])
def test_a_sensor_without_faults_runs_as_one_whose_fault_draws_never_fire(preset):
    # The loop does not draw the fault numbers of a sensor whose dropout and outlier
    # probabilities are 0; with probabilities of 1e-300 it draws them, and (short of a
    # draw of exactly 0) none fires. The two records are the same bit for bit only if the
    # skipped draws leave every other number and the reading of each sensor as they were.
    never = {
        f"sensors.{sensor}_{fault}": 1e-300
        for sensor in ("twist", "pose")
        for fault in ("dropout", "outlier_probability")
    }
    faultless = simulate(load_scenario(preset)).data
    drawn = simulate(load_scenario(preset, overrides=never)).data
    assert np.array_equal(faultless, drawn, equal_nan=True)
    # The fault draws are read: probabilities that fire change the record.
    fired = simulate(load_scenario(preset, overrides={"sensors.pose_dropout": 0.5})).data
    assert not np.array_equal(faultless, fired, equal_nan=True)
