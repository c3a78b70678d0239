"""Batches: every run equals the single run of its seed, bit for bit, for any N and thread
count; decimated series; argument checks (seeds are integers 0 <= seed < 2**62, nothing is
truncated)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from neurotrack import batch as batch_module
from neurotrack import load_scenario, simulate
from neurotrack.batch import METRIC_NAMES, SEED_LIMIT, check_seeds, simulate_batch
from neurotrack.errors import InputError
from neurotrack.scenario import with_overrides


def _single(scenario, seed):
    s = scenario.model_copy(update={"sim": scenario.sim.model_copy(update={"seed": seed})})
    return simulate(s)


def _vector(metrics):
    return np.array([np.nan if metrics[k] is None else metrics[k] for k in METRIC_NAMES])


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(
        "report",
        overrides={
            "sim.duration": 3.0,
            "sensors.pose_dropout": 0.2,
            "estimator.gate_probability": 0.99,
        },
    )


@pytest.mark.parametrize("n_runs,threads", [(1, 1), (5, 1), (5, 2), (17, 2)])
def test_batch_runs_equal_single_runs(scenario, n_runs, threads):
    batch = simulate_batch(scenario, n_runs=n_runs, threads=threads)
    assert batch.seeds.tolist() == list(range(n_runs))
    assert not batch.diverged.any()
    for i in sorted({0, n_runs // 2, n_runs - 1}):
        single = _vector(_single(scenario, i).metrics())
        assert np.array_equal(batch.metrics[i], single, equal_nan=True)


def test_results_do_not_depend_on_batch_size_or_threads(scenario):
    seeds = [11, 3, 7, 3, 250]
    a = simulate_batch(scenario, seeds=seeds, threads=1)
    b = simulate_batch(scenario, seeds=seeds, threads=2)
    c = simulate_batch(scenario, seeds=[7])
    assert a.metrics.tobytes() == b.metrics.tobytes()
    assert np.array_equal(a.metrics[2], c.metrics[0], equal_nan=True)
    assert np.array_equal(a.metrics[1], a.metrics[3], equal_nan=True)  # same seed twice
    assert not np.array_equal(a.metrics[0], a.metrics[1])


@pytest.mark.parametrize("n_runs,threads", [(3, 5), (7, 3)])
def test_every_split_of_the_robots_among_threads_gives_the_same_batch(scenario, n_runs, threads):
    # More threads than robots, and ranges of unequal size: every robot's rows are its own.
    one = simulate_batch(scenario, n_runs=n_runs, threads=1, keep_every=10)
    split = simulate_batch(scenario, n_runs=n_runs, threads=threads, keep_every=10)
    for name in ("metrics", "diverged", "position_error", "nees"):
        assert getattr(one, name).tobytes() == getattr(split, name).tobytes(), name


def test_the_threads_cover_the_robots_once_and_a_failure_in_any_is_raised(monkeypatch):
    calls = []

    def run_batch(first, last, *arguments):
        calls.append((first, last, arguments))
        if first > 0 and arguments == ("fail",):
            raise ValueError(f"robots {first}..{last - 1}")

    monkeypatch.setattr(batch_module, "run_batch", run_batch)
    with pytest.raises(ValueError, match="robots"):
        batch_module._run_in_threads(10, 3, ("fail",))
    assert sorted(calls) == [(0, 3, ("fail",)), (3, 7, ("fail",)), (7, 10, ("fail",))]
    calls.clear()
    batch_module._run_in_threads(2, 8, ())
    assert sorted(calls) == [(0, 1, ()), (1, 2, ())]


def test_kept_series_are_the_single_runs_rows(scenario):
    batch = simulate_batch(scenario, seeds=[4, 9], keep_every=25)
    assert batch.position_error.shape == (2, 13) and batch.t.shape == (13,)
    np.testing.assert_allclose(batch.t, np.arange(13) * 0.25)
    for i, seed in enumerate((4, 9)):
        r = _single(scenario, seed)
        np.testing.assert_array_equal(batch.position_error[i], np.hypot(r["e_d"], r["e_l"])[::25])
        np.testing.assert_array_equal(batch.nees[i], r["nees"][::25])


def test_table_has_a_row_per_run(scenario):
    frame = simulate_batch(scenario, n_runs=3).to_pandas()
    assert list(frame.columns[:2]) == ["seed", "diverged"]
    assert list(frame.columns[2:]) == list(METRIC_NAMES)
    assert frame["seed"].tolist() == [0, 1, 2]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"seeds": [1], "n_runs": 1},
        {"n_runs": 0},
        {"seeds": [-1]},
        {"seeds": []},
        {"n_runs": 2, "keep_every": 0},
    ],
)
def test_bad_arguments(scenario, kwargs):
    with pytest.raises(ValueError):
        simulate_batch(scenario, **kwargs)


def test_a_diverging_run_is_flagged_not_fatal():
    s = load_scenario(
        "report",
        overrides={
            "sim.duration": 3.0,
            "controller.c4": 500.0,
            "controller.c5": 500.0,
            "estimator.kind": "oracle",
        },
    )
    batch = simulate_batch(s, n_runs=2)
    assert batch.diverged.all()
    assert np.isnan(batch.metrics).all()


def test_runs_with_their_own_parameters(scenario):
    overrides = [
        {"controller.c1": 1.0},
        {"controller.c1": 4.0},
        {"controller.c1": 1.0},
        {"controller.kind": "conventional"},
    ]
    batch = simulate_batch(scenario, seeds=[0, 1, 2, 3], overrides=overrides)
    for i, ov in enumerate(overrides):
        variant = load_scenario(
            "report",
            overrides={
                "sim.duration": 3.0,
                "sensors.pose_dropout": 0.2,
                "estimator.gate_probability": 0.99,
                **ov,
            },
        )
        single = _vector(_single(variant, i).metrics())
        assert np.array_equal(batch.metrics[i], single, equal_nan=True)
    frame = batch.to_pandas()
    assert frame["controller.c1"].tolist()[:3] == [1.0, 4.0, 1.0]
    assert frame["controller.kind"].tolist()[3] == "conventional"
    with pytest.raises(ValueError):
        simulate_batch(scenario, seeds=[0, 1], overrides=[{}])


def test_overrides_keep_unset_settings_unset():
    base = load_scenario("report", overrides={"sim.duration": 1.0, "sensors.pose_rate": None})
    batch = simulate_batch(base, seeds=[0], overrides=[{"controller.c1": 3.0}], keep_every=1)
    variant = load_scenario(
        "report", overrides={"sim.duration": 1.0, "sensors.pose_rate": None, "controller.c1": 3.0}
    )
    r = _single(variant, 0)
    assert np.isfinite(r["z_x"]).all()  # a pose reading every step
    np.testing.assert_array_equal(batch.nees[0], r["nees"])


RANGE = "0 <= seed < 2**62"


@pytest.mark.parametrize(
    "seeds, needle",
    [
        ([1.5], r"seeds\[0\] = 1.5"),
        ([0, 2.0], r"seeds\[1\] = 2.0"),
        ([-1], r"seeds\[0\] = -1"),
        ([2**62], r"seeds\[0\] = 4611686018427387904"),
        ([10**5000], r"seeds\[0\] = an integer of 16610 bits"),
        ([True], r"seeds\[0\] = True"),
        ([float("nan")], r"seeds\[0\] = nan"),
        ([0, "1"], r"seeds\[1\] = '1'"),
        (np.array([1.0]), "got an array of float64"),
        (np.array([2**62], dtype=np.uint64), r"seeds\[0\] = 4611686018427387904"),
        (np.array([[1]]), r"shape \(1, 1\)"),
        ("12", "got '12'"),
        (7, "got 7"),
        ([], "non-empty"),
    ],
)
def test_bad_seeds_are_refused_with_the_range(scenario, seeds, needle):
    with pytest.raises(InputError, match=needle) as info:
        simulate_batch(scenario, seeds=seeds)
    assert "seeds" in str(info.value) and RANGE in str(info.value)


@given(st.integers(-(2**70), 2**70) | st.sampled_from([0, 1, SEED_LIMIT - 1, SEED_LIMIT]))
def test_a_seed_is_taken_exactly_or_refused(seed):
    if 0 <= seed < SEED_LIMIT:
        for given_as in ([seed], np.array([seed], dtype=np.int64), [np.uint64(seed)]):
            out = check_seeds(given_as)
            assert out.dtype == np.int64 and int(out[0]) == seed
    else:
        with pytest.raises(InputError, match=re.escape(RANGE)):
            check_seeds([seed])


@given(st.floats(allow_nan=True, allow_infinity=True) | st.booleans())
def test_a_float_or_bool_seed_is_never_truncated(seed):
    with pytest.raises(InputError, match=re.escape(RANGE)):
        check_seeds([0, seed])


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"n_runs": 1.5}, "n_runs"),
        ({"n_runs": True}, "n_runs"),
        ({"n_runs": 2, "keep_every": 2.5}, "keep_every"),
        ({"n_runs": 2, "threads": 0}, "threads"),
        ({"seeds": [0], "threads": "2"}, "threads"),
    ],
)
def test_other_bad_arguments_name_the_argument(scenario, kwargs, key):
    with pytest.raises(InputError, match=rf"^{key} must be an integer >= 1"):
        simulate_batch(scenario, **kwargs)


def test_the_largest_seeds_run_as_their_single_runs(scenario):
    top = with_overrides(scenario, {"sim.seed": SEED_LIMIT - 2})
    batch = simulate_batch(top, n_runs=2)
    assert batch.seeds.tolist() == [SEED_LIMIT - 2, SEED_LIMIT - 1]
    assert np.array_equal(
        batch.metrics[1], _vector(_single(scenario, SEED_LIMIT - 1).metrics()), equal_nan=True
    )
    with pytest.raises(InputError, match=rf"n_runs = 3 from sim.seed = {SEED_LIMIT - 2}") as info:
        simulate_batch(top, n_runs=3)
    assert RANGE in str(info.value)
