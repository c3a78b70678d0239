"""Many robots in a compiled call per thread: Monte Carlo over noise realisations.

Every robot of a batch runs the single-robot loop (:func:`neurotrack.loop.run_stretch`)
with its own seed: the robots are split into one range per thread, each run by a compiled
loop over its robots (:func:`run_batch`), and each robot seeds its own streams from
its seed (:func:`neurotrack.sensors.seed_noise`, the same streams as a single run, no
Python object per robot) and runs the loop with no record: its metrics are accumulated as
the loop writes each row (:func:`neurotrack.metrics.metrics_add`, the step
:func:`neurotrack.metrics.metric_vector` takes on a single run's record), and only the rows
of a decimated position error and NEES are kept, on request.  So run i of a batch equals
``simulate`` with ``sim.seed = seeds[i]`` bit for bit, whatever N, the thread count or the
machine, and memory is O(N) plus the kept rows.
"""

from __future__ import annotations

import itertools
import json
import threading
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numba import get_num_threads, njit

from neurotrack.errors import InputError
from neurotrack.layout import C_ED, C_EL, C_NEES, METRIC_NAMES, N_COLUMNS, N_METRICS
from neurotrack.loop import LoopFeatures, LoopInputs, features_of, initial_state, run_stretch
from neurotrack.lowering import kernel_inputs
from neurotrack.metrics import N_ACCUMULATOR, metric_vector, metrics_finish, metrics_start
from neurotrack.params import CONTROLLER, is_external
from neurotrack.reference import reference_table
from neurotrack.scenario import SEED_LIMIT, Scenario, with_overrides
from neurotrack.sensors import seed_noise
from neurotrack.simulate import SimulationError, revalidate, simulate

__all__ = ["METRIC_NAMES", "SEED_LIMIT", "BatchResult", "check_seeds", "simulate_batch"]

# Every run's seed is a valid sim.seed (0 <= seed < SEED_LIMIT = 2**62, the scenario's
# range), so that run i of a batch is the single run of its seed.
_SEED_RANGE = "0 <= seed < 2**62"


def _show(value) -> str:
    """A value for a message, short (an int of thousands of digits has no repr)."""
    if isinstance(value, int) and value.bit_length() > 128:
        return f"an integer of {value.bit_length()} bits"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_integer(value) -> bool:
    """An int or numpy integer, not a bool (which is an int to Python)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_seeds(seeds) -> np.ndarray:
    """Seeds as an int64 array, every one an integer in ``0 <= seed < SEED_LIMIT``.

    Parameters
    ----------
    seeds : sequence of int or ndarray of integers
        Not empty.  Floats (even ``2.0``), bools, NaN and strings are refused rather
        than converted: ``1.5`` would otherwise run as seed 1.

    Returns
    -------
    ndarray of int64, shape (N,)

    Raises
    ------
    neurotrack.errors.InputError
        Naming the first seed out of type or range, and the range allowed.
    """
    empty = f"seeds must be a non-empty list of integers {_SEED_RANGE}"
    if isinstance(seeds, np.ndarray):
        if seeds.ndim != 1:
            raise InputError(
                f"seeds must be a 1-d list of integers {_SEED_RANGE}, got an array of shape "
                f"{seeds.shape}"
            )
        if seeds.dtype.kind in "iu":
            bad = np.flatnonzero((seeds < 0) | (seeds >= SEED_LIMIT))
            if bad.size:
                i = int(bad[0])
                raise InputError(f"seeds[{i}] = {int(seeds[i])}: a seed must be {_SEED_RANGE}")
            if seeds.size == 0:
                raise InputError(empty)
            return np.asarray(seeds, dtype=np.int64)
        if seeds.dtype.kind != "O":
            raise InputError(f"seeds must be integers {_SEED_RANGE}, got an array of {seeds.dtype}")
    elif isinstance(seeds, (str, bytes)) or not isinstance(seeds, Iterable):
        raise InputError(f"seeds must be a list of integers {_SEED_RANGE}, got {_show(seeds)}")
    values = list(seeds)
    for i, seed in enumerate(values):
        if not _is_integer(seed) or not 0 <= seed < SEED_LIMIT:
            raise InputError(f"seeds[{i}] = {_show(seed)}: a seed must be an integer {_SEED_RANGE}")
    if not values:
        raise InputError(empty)
    return np.asarray(values, dtype=np.int64)


def _positive_int(name: str, value) -> int:
    """``value`` if it is an integer >= 1, else an InputError naming ``name``."""
    if not _is_integer(value) or value < 1:
        raise InputError(f"{name} must be an integer >= 1 (got {_show(value)})")
    return int(value)


# nogil, not parallel=True: the robots are split among Python threads
# (:func:`_run_in_threads`). Lowering numba's parallel loop, whose kernel holds the whole
# loop's code, took about 13 s of a cold `montecarlo`; this plain loop compiles in 3-4 s.
@njit(cache=True, nogil=True, forceinline=False)
def run_batch(
    first,
    last,
    robot,
    gains,
    ref,
    dist,
    sim,
    est,
    twist_sensor,
    pose_sensor,
    accel_std,
    z0,
    plant,
    actuator,
    schedule,
    wheels,
    references,
    seeds,
    replays,
    pursuit,
    lqr,
    encoders,
    resets,
    ekf,
    v0,
    w0,
    settling_tolerance,
    keep_every,
    metrics,
    diverged,
    position_error,
    nees,
):
    """Run robots ``first`` to ``last - 1`` one after the other; keep metrics only.

    Several threads call it at once on disjoint ranges of robots (:func:`_run_in_threads`):
    each writes only its robots' rows of the outputs.

    Parameters
    ----------
    first, last : int
        The range of robots (rows of the outputs) to run.
    robot, gains, ref, dist, sim, est, twist_sensor, pose_sensor, accel_std, z0, plant,
    actuator, schedule, wheels, references
        The fields of the :class:`neurotrack.loop.LoopInputs` shared by every robot (the
        plant is the ideal one, which holds no state; the reference table is filled once
        for the whole batch by :func:`simulate_batch`), passed field by field and built
        into the record here, as numba's parallel loop needed them.
    seeds : ndarray of int64, shape (N,)
        Each robot's seed: its streams are seeded here (:func:`neurotrack.sensors.seed_noise`).
    replays : bool or None
        True with ``estimator.lag_handling = "refilter"``, else None: the replay is compiled
        only into the batch that needs it (:func:`neurotrack.loop.run_stretch`).
    pursuit, lqr, encoders, resets, ekf : bool or None
        The features the runs use, passed on to :func:`neurotrack.loop.run_stretch`
        (:meth:`neurotrack.loop.LoopFeatures.arguments`).
    v0, w0, settling_tolerance : float
        For :func:`neurotrack.metrics.metrics_start`.
    keep_every : int
        Keep every k-th row of the position error and NEES (0: none).
    metrics : ndarray, shape (N, N_METRICS)
        Receives each robot's metrics (NaN rows for a diverged robot).
    diverged : ndarray of bool, shape (N,)
        Receives whether a robot's state became non-finite.
    position_error, nees : ndarray, shape (N, K)
        Receive the kept rows (K = 0 when ``keep_every`` is 0).
    """
    n_rows = sim.n_steps + 1
    n_kept = position_error.shape[1]
    for i in range(first, last):
        inputs = LoopInputs(
            robot,
            gains,
            ref,
            dist,
            sim,
            est,
            twist_sensor,
            pose_sensor,
            accel_std,
            z0,
            plant,
            actuator,
            schedule,
            wheels,
            references,
        )
        # No record: the metrics are accumulated row by row as the loop writes them, and
        # the log holds only the kept rows and a scratch row.
        acc = np.empty(N_ACCUMULATOR)
        metrics_start(acc, v0, w0, settling_tolerance)
        log = np.empty((n_kept + 1, N_COLUMNS))
        state = initial_state(inputs, seed_noise(seeds[i]), keep_every, acc)
        # Typed int64 and bool, not as the literals 0 and False: the single run's signature,
        # so that the loop is compiled once for both (numba compiles a literal anew).
        k0, resume = np.int64(0), np.bool_(False)
        if replays is None:
            _, rows = run_stretch(
                inputs, log, state, k0, resume, None, pursuit, lqr, encoders, resets, ekf
            )
        else:
            priors = (state.prior, state.tau_history)
            _, rows = run_stretch(
                inputs, log, state, k0, resume, priors, pursuit, lqr, encoders, resets, ekf
            )
        if rows < n_rows:
            diverged[i] = True
            metrics[i, :] = np.nan
            position_error[i, :] = np.nan
            nees[i, :] = np.nan
            continue
        diverged[i] = False
        metrics_finish(acc, sim.dt, metrics[i])
        for j in range(n_kept):
            position_error[i, j] = np.hypot(log[j, C_ED], log[j, C_EL])
            nees[i, j] = log[j, C_NEES]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The runs of a batch: one row per robot.

    Attributes
    ----------
    scenario : neurotrack.scenario.Scenario
        The shared scenario (its ``sim.seed`` is not used: see ``seeds``).
    seeds : ndarray of int64, shape (N,)
        Each run's seed.
    metrics : ndarray, shape (N, len(METRIC_NAMES))
        Each run's metrics; NaN where ``Result.metrics()`` gives None, and for a run
        that diverged.
    diverged : ndarray of bool, shape (N,)
    t : ndarray, shape (K,) or None
        Times of the kept rows, s.
    position_error : ndarray, shape (N, K) or None
        True position error √(e_D² + e_L²) at the kept rows, m.
    nees : ndarray, shape (N, K) or None
        Pose NEES at the kept rows (NaN with the oracle).
    parameters : tuple of dict or None
        Each run's overrides, when the runs had their own parameter values.
    """

    scenario: Scenario
    seeds: np.ndarray
    metrics: np.ndarray
    diverged: np.ndarray
    t: np.ndarray | None = None
    position_error: np.ndarray | None = None
    nees: np.ndarray | None = None
    parameters: tuple | None = None

    @property
    def metric_names(self) -> tuple[str, ...]:
        """Column labels of :attr:`metrics`."""
        return METRIC_NAMES

    def to_pandas(self):
        """One row per run: its parameters (with ``overrides``), ``seed``, ``diverged``,
        then every metric (needs pandas)."""
        import pandas as pd  # optional extra: only this export needs it

        frame = pd.DataFrame(self.metrics, columns=list(METRIC_NAMES))
        frame.insert(0, "diverged", self.diverged)
        frame.insert(0, "seed", self.seeds)
        if self.parameters is not None:
            keys = sorted({k for p in self.parameters for k in p})
            for j, key in enumerate(keys):
                frame.insert(j, key, [p.get(key) for p in self.parameters])
        return frame


def loop_features(scenarios: Iterable[Scenario]) -> LoopFeatures:
    """The loop features that any of the scenarios' runs uses (their union).

    Hand it to each of their runs (``simulate``'s and :func:`simulate_batch`'s ``features``)
    so that numba compiles one loop for all of them (:class:`neurotrack.loop.LoopFeatures`).

    Parameters
    ----------
    scenarios : iterable of neurotrack.scenario.Scenario

    Returns
    -------
    neurotrack.loop.LoopFeatures
    """
    used = LoopFeatures()
    for scenario in scenarios:
        if scenario.plant.kind != "ideal":
            # No feature depends on the plant: lowered as on the ideal plant, a MuJoCo
            # scenario needs no robot built (kernel_inputs asks for one).
            ideal = scenario.plant.model_copy(update={"kind": "ideal"})
            scenario = scenario.model_copy(update={"plant": ideal})
        inputs, _ = kernel_inputs(scenario, draw=False)
        used = used.union(features_of(inputs))
    return used


def simulate_batch(
    scenario: Scenario,
    seeds: Sequence[int] | np.ndarray | None = None,
    n_runs: int | None = None,
    keep_every: int | None = None,
    threads: int | None = None,
    overrides: Sequence[Mapping[str, object]] | None = None,
    features: LoopFeatures | None = None,
) -> BatchResult:
    """Run a scenario for many seeds in one compiled, parallel call.

    With ``overrides`` each run may also have its own parameter values: the runs are
    grouped by identical overrides and each group is one compiled call (the compiled
    loop shares one parameter set across its robots).

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
        Validated again first (:func:`neurotrack.simulate.revalidate`).
    seeds : sequence of int, optional
        Each run's seed, an integer ``0 <= seed < 2**62`` (:data:`SEED_LIMIT`;
        :func:`check_seeds`).
    n_runs : int, optional
        Without ``seeds``: run seeds ``sim.seed``, ``sim.seed + 1``, … ``sim.seed + n_runs - 1``
        (the last one below :data:`SEED_LIMIT`).
    keep_every : int, optional
        Also keep every k-th row of each run's position error and NEES.
    threads : int, optional
        Threads for the loop over robots, >= 1 (default: numba's thread count, all cores).
    overrides : sequence of mapping, optional
        One mapping of dotted keys per run (``{"controller.c1": 3.0}``), applied to the
        scenario for that run; its keys become columns of :meth:`BatchResult.to_pandas`.
    features : neurotrack.loop.LoopFeatures, optional
        Loop features to compile in besides the scenario's own: a command that runs other
        scenarios too passes their union (:func:`loop_features`), so that one compiled loop
        serves all of them.  The results do not depend on it.

    Returns
    -------
    BatchResult
        Run i equals ``simulate`` of the scenario with ``sim.seed = seeds[i]``: the
        same metrics bit for bit.

    Raises
    ------
    neurotrack.errors.InputError
        Neither or both of ``seeds`` and ``n_runs``; a seed that is not an integer in
        ``0 <= seed < 2**62``; ``n_runs``, ``keep_every`` or ``threads`` not an integer
        >= 1; ``overrides`` of another length than the runs.
    neurotrack.scenario.ScenarioError
        The scenario is not valid (changed after validation), or an override does not
        fit the schema.
    """
    scenario = revalidate(scenario, "simulate_batch")
    if (seeds is None) == (n_runs is None):
        raise InputError("simulate_batch: give either seeds or n_runs")
    if n_runs is not None:
        n_runs = _positive_int("n_runs", n_runs)
        first = int(scenario.sim.seed)
        if first + n_runs > SEED_LIMIT:
            raise InputError(
                f"n_runs = {n_runs} from sim.seed = {first} reaches seed {first + n_runs - 1}: "
                f"a seed must be {_SEED_RANGE}"
            )
        seeds = first + np.arange(n_runs, dtype=np.int64)
    seeds = check_seeds(seeds)
    if keep_every is not None:
        keep_every = _positive_int("keep_every", keep_every)
    if threads is not None:
        threads = _positive_int("threads", threads)
    if overrides is not None:
        return _batch_with_overrides(
            scenario, seeds, keep_every, threads, list(overrides), features
        )
    if scenario.plant.kind != "ideal" or is_external(CONTROLLER.code(scenario.controller.kind)):
        return _batch_one_by_one(scenario, seeds, keep_every, threads, features)
    inputs, _ = kernel_inputs(scenario, draw=False)
    n = seeds.size
    k, metrics, diverged, position_error, nees = _outputs(scenario, n, keep_every)
    v0, w0 = scenario.initial.twist
    settings = (float(v0), float(w0), float(scenario.metrics.settling_tolerance), k)
    if inputs.references.shape[0] == 0:
        # The reference is the same for every robot: computed once for the whole batch.
        inputs = inputs._replace(
            references=reference_table(inputs.ref, inputs.sim.dt, inputs.sim.n_steps)
        )
    flags = features_of(inputs).union(features).arguments()
    arguments = (*inputs, seeds, *flags, *settings, metrics, diverged, position_error, nees)
    _run_in_threads(n, int(threads or get_num_threads()), arguments)
    t = np.arange(position_error.shape[1]) * k * inputs.sim.dt if k else None
    return BatchResult(
        scenario, seeds, metrics, diverged, t, position_error if k else None, nees if k else None
    )


def _run_in_threads(n: int, threads: int, arguments: tuple) -> None:
    """Run robots 0 to n - 1 with :func:`run_batch`, split into ``threads`` contiguous ranges
    of (nearly) equal size, the first in this thread and each other in a thread of its own;
    ``arguments`` are run_batch's after ``first, last``.  A robot's result does not depend on
    the split."""
    bounds = np.linspace(0, n, min(threads, n) + 1).round().astype(np.int64).tolist()
    (first, last), *others = itertools.pairwise(bounds)
    if not others:
        run_batch(first, last, *arguments)
        return
    failed: list[BaseException] = []

    def run(a: int, b: int) -> None:
        try:
            run_batch(a, b, *arguments)
        except BaseException as exc:  # re-raised in the calling thread
            failed.append(exc)

    started = [threading.Thread(target=run, args=ab) for ab in others]
    for thread in started:
        thread.start()
    run(first, last)
    for thread in started:
        thread.join()
    if failed:
        raise failed[0]


def _outputs(scenario, n: int, keep_every: int | None):
    """(k, metrics, diverged, position_error, nees): a batch's output arrays for n runs,
    keeping every k-th row (k = 0: none kept)."""
    k = int(keep_every or 0)
    n_kept = (scenario.n_steps // k + 1) if k else 0
    return (
        k,
        np.empty((n, N_METRICS)),
        np.zeros(n, dtype=np.bool_),
        np.empty((n, n_kept)),
        np.empty((n, n_kept)),
    )


def _batch_one_by_one(scenario, seeds, keep_every, threads, features) -> BatchResult:
    """A batch on a plant with state of its own (MuJoCo), or of a Python controller: one
    :func:`simulate` per seed.

    Each run has its own physics model and data, or its own controller object, so the
    runs are independent and equal their single runs by construction.  They run side by
    side in ``threads`` threads (default: numba's thread count): the compiled loop, MuJoCo
    steps included, releases the GIL (a Python controller holds it while it computes).
    """
    k, metrics, diverged, position_error, nees = _outputs(scenario, seeds.size, keep_every)
    rows = np.arange(position_error.shape[1]) * k
    v0, w0 = (float(x) for x in scenario.initial.twist)
    dt, tolerance = float(scenario.sim.dt), float(scenario.metrics.settling_tolerance)

    def run(i: int) -> None:
        seed = int(seeds[i])
        try:
            run = with_overrides(scenario, {"sim.seed": seed}, f"seed {seed}")
            log = simulate(run, features=features).data
        except SimulationError:
            diverged[i] = True
            metrics[i] = position_error[i] = nees[i] = np.nan
            return
        metric_vector(log, dt, v0, w0, tolerance, metrics[i])
        position_error[i] = np.hypot(log[rows, C_ED], log[rows, C_EL])
        nees[i] = log[rows, C_NEES]

    with ThreadPoolExecutor(max_workers=int(threads or get_num_threads())) as pool:
        # Each run writes its own rows; list() re-raises any error a run met.
        list(pool.map(run, range(seeds.size)))
    t = rows * dt if k else None
    return BatchResult(
        scenario, seeds, metrics, diverged, t, position_error if k else None, nees if k else None
    )


def _batch_with_overrides(scenario, seeds, keep_every, threads, overrides, features) -> BatchResult:
    if len(overrides) != seeds.size:
        raise InputError(
            f"overrides must hold one mapping per run: {len(overrides)} for {seeds.size} runs"
        )
    groups: dict[str, list[int]] = {}
    for i, ov in enumerate(overrides):
        groups.setdefault(json.dumps(dict(ov), sort_keys=True, default=str), []).append(i)
    variants = {
        key: with_overrides(scenario, json.loads(key), f"overrides of run {rows[0]}")
        for key, rows in groups.items()
    }
    # One compiled loop for all the groups, whatever features their overrides turn on.
    features = loop_features(variants.values()).union(features)
    parts = {}
    for key, rows in groups.items():
        batch = simulate_batch(
            variants[key],
            seeds=seeds[rows],
            keep_every=keep_every,
            threads=threads,
            features=features,
        )
        parts[key] = (rows, batch)
    first = next(iter(parts.values()))[1]
    n = seeds.size
    metrics = np.empty((n, N_METRICS))
    diverged = np.zeros(n, dtype=np.bool_)
    kept = first.position_error.shape[1] if first.position_error is not None else None
    position_error = np.empty((n, kept)) if kept is not None else None
    nees = np.empty((n, kept)) if kept is not None else None
    for rows, part in parts.values():
        metrics[rows] = part.metrics
        diverged[rows] = part.diverged
        if position_error is not None and nees is not None:
            if part.position_error is None or part.position_error.shape[1] != kept:
                raise ValueError(
                    "overrides that change sim.dt or sim.duration cannot keep "
                    "series of one length; drop keep_every"
                )
            position_error[rows] = part.position_error
            nees[rows] = part.nees
    return BatchResult(
        scenario,
        seeds,
        metrics,
        diverged,
        first.t,
        position_error,
        nees,
        tuple(dict(ov) for ov in overrides),
    )
