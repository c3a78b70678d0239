"""Where the runs of a Monte Carlo or a sweep execute: this process, a pool, a Dask cluster.

The robots are split into *tasks* of at most ``chunk`` robots (default
:data:`DEFAULT_CHUNK`); a task is one call of :func:`run_pieces`, which runs
:func:`neurotrack.batch.simulate_batch` on explicit seeds.  Run i of a batch equals
``simulate`` with ``sim.seed = seeds[i]`` bit for bit whatever the batch around it, so the
results are the same, bit for bit, for any number of workers, any chunk size, in this
process, on a process pool or on a cluster.

Before anything runs, :func:`check_memory` compares a request's memory estimate with a limit
(by default :data:`MEMORY_FRACTION` of this machine's memory, :func:`machine_memory`), and
:func:`check_address` refuses a ``--cluster`` address that is not one.
"""

from __future__ import annotations

import contextlib
import ipaddress
import math
import multiprocessing
import os
import re
import threading
import time
import tomllib
import uuid
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import numpy as np

from neurotrack.batch import simulate_batch
from neurotrack.experiments.errors import SweepError, WorkerError
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import LoopFeatures
from neurotrack.scenario import Scenario, StabilityWarning, validate_scenario

DEFAULT_CHUNK = 256
"""Robots per task: enough that a task's overhead (scheduling, noise set-up) is small."""

MEMORY_FRACTION = 0.75
"""Share of this machine's memory (:func:`machine_memory`) a Monte Carlo or a sweep may be
estimated to need before it is refused; ``--max-memory`` sets another limit."""


def _scenario_from_toml(text: str) -> Scenario:
    with warnings.catch_warnings():
        # The command that made the task has warned once already.
        warnings.simplefilter("ignore", StabilityWarning)
        return validate_scenario(tomllib.loads(text), "task scenario")


def run_pieces(
    pieces: Sequence[tuple[str, np.ndarray]],
    keep_every: int | None = None,
    threads: int | None = None,
    features: LoopFeatures | None = None,
) -> list[dict[str, np.ndarray | None]]:
    """Run one task: :func:`neurotrack.batch.simulate_batch` on each piece.

    This is the function a worker process or a Dask worker runs; it takes and returns
    only plain data (TOML text and numpy arrays), so it needs nothing but neurotrack
    installed on the worker.

    Parameters
    ----------
    pieces : sequence of (str, ndarray)
        Per piece, a scenario as TOML text (:func:`neurotrack.scenario.scenario_to_toml`)
        and the seeds (int64) to run it with.
    keep_every : int, optional
        Keep every k-th row of each run's position error and NEES.
    threads : int, optional
        Threads for each batch (default: all cores).
    features : neurotrack.loop.LoopFeatures, optional
        The loop features of the whole command's scenarios, so that every task compiles the
        same loop (:func:`neurotrack.batch.loop_features`).

    Returns
    -------
    list of dict
        Per piece: ``seeds``, ``metrics`` (N, len(METRIC_NAMES)), ``diverged`` and, with
        ``keep_every``, ``t``, ``position_error`` and ``nees`` (else None).
    """
    out = []
    for text, seeds in pieces:
        seeds = np.asarray(seeds, dtype=np.int64)
        batch = simulate_batch(
            _scenario_from_toml(text),
            seeds=seeds,
            keep_every=keep_every,
            threads=threads,
            features=features,
        )
        if not np.array_equal(batch.seeds, seeds):
            raise RuntimeError("simulate_batch returned other seeds than asked for")
        out.append(
            {
                "seeds": np.asarray(batch.seeds, dtype=np.int64),
                "metrics": np.asarray(batch.metrics, dtype=float),
                "diverged": np.asarray(batch.diverged, dtype=bool),
                "t": None if batch.t is None else np.asarray(batch.t),
                "position_error": (
                    None if batch.position_error is None else np.asarray(batch.position_error)
                ),
                "nees": None if batch.nees is None else np.asarray(batch.nees),
            }
        )
    return out


@dataclass(frozen=True)
class Piece:
    """Consecutive seeds of one owner (a sweep's cell, or the one Monte Carlo)."""

    owner: int  # index of the cell (0 for a Monte Carlo)
    start: int  # position of its first seed among the owner's seeds
    text: str  # the owner's scenario as TOML
    seeds: np.ndarray


def pack_tasks(owners: Sequence[tuple[int, str, np.ndarray]], chunk: int) -> list[list[Piece]]:
    """Split each owner's seeds into pieces of ≤ chunk and pack them into tasks of ≤ chunk.

    Consecutive small cells share a task, so a grid of many cells with few runs each
    still makes few, large tasks.

    Parameters
    ----------
    owners : sequence of (int, str, ndarray)
        Per owner: its index, its scenario as TOML text and its seeds (int64).
    chunk : int
        Largest number of robots per task.
    """
    tasks: list[list[Piece]] = []
    current: list[Piece] = []
    size = 0
    for owner, text, seeds in owners:
        for start in range(0, len(seeds), chunk):
            piece = Piece(owner, start, text, seeds[start : start + chunk])
            if current and size + len(piece.seeds) > chunk:
                tasks.append(current)
                current, size = [], 0
            current.append(piece)
            size += len(piece.seeds)
    if current:
        tasks.append(current)
    return tasks


def _exit_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when the process that started it is gone.

    A parent stopped without a chance to clean up (SIGKILL) would otherwise leave its
    workers waiting for tasks for ever.
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="neurotrack-parent-watch", daemon=True).start()


def _cpu_count() -> int:
    return os.cpu_count() or 1


# ---------------------------------------------------------------------------------------
# Memory of a request


def machine_memory() -> int | None:
    """Bytes of memory this process can have: the physical memory, or the cgroup's
    ``memory.max`` when a container sets a lower one; None where neither is known."""
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (OSError, ValueError):
        physical = None
    limit = None
    with contextlib.suppress(OSError, ValueError):
        # "max" (no limit) fails int() and leaves the physical memory.
        limit = int(Path("/sys/fs/cgroup/memory.max").read_text(encoding="ascii").strip())
    known = [m for m in (physical, limit) if m is not None and m > 0]
    return min(known) if known else None


def robot_bytes(n_steps: int) -> int:
    """Memory of one robot being simulated at most, bytes: a full log (one row of
    :data:`neurotrack.layout.N_COLUMNS` float64 per step), what a run on the MuJoCo plant or
    with a Python controller keeps (a compiled batch robot keeps only its kept rows; its
    random numbers are drawn step by step)."""
    return (int(n_steps) + 1) * N_COLUMNS * 8


def concurrent_robots(workers: int | None, threads: int | None, n_robots: int, chunk: int) -> int:
    """How many of ``n_robots`` this machine simulates at once, in tasks of ``chunk``: one
    per numba thread of every process (:meth:`Runner.run` shares the cores out over a
    pool's processes), at most a task's robots per process."""
    n_tasks = -(-int(n_robots) // max(1, int(chunk)))
    n_proc = max(1, min(1 if workers is None else int(workers), n_tasks))
    if n_proc == 1:
        per_process = int(threads) if threads else _cpu_count()
    else:
        per_process = int(threads) if threads else max(1, _cpu_count() // n_proc)
    return min(n_proc * min(per_process, int(chunk)), int(n_robots))


def size_text(n_bytes: float) -> str:
    """Bytes as a message shows them: ``7,357 GB``, ``19.0 GB``, ``12.5 MB`` (10⁹ and 10⁶
    bytes)."""
    if n_bytes >= 1e11:
        return f"{n_bytes / 1e9:,.0f} GB"
    if n_bytes >= 1e8:
        return f"{n_bytes / 1e9:.1f} GB"
    return f"{n_bytes / 1e6:.1f} MB"


def check_memory(needed: int, what: str, fewer: str, max_memory: float | None = None) -> None:
    """Refuse a request whose memory estimate exceeds the limit, before anything runs.

    Parameters
    ----------
    needed : int
        The request's estimated memory, bytes.
    what : str
        The request, as the message names it (``"the Monte Carlo of 1,000 runs"``).
    fewer : str
        How to ask for less (``"ask for fewer runs"``).
    max_memory : float, optional
        The limit, GB (10⁹ bytes); default :data:`MEMORY_FRACTION` of
        :func:`machine_memory` (no limit where the machine's memory is unknown).

    Raises
    ------
    SweepError
        The estimate exceeds the limit; the message gives both and the option that raises
        the limit (``--max-memory GB``, ``max_memory`` in Python).
    """
    if max_memory is not None:
        if not (math.isfinite(max_memory) and max_memory > 0):
            raise SweepError(f"--max-memory must be a number of GB > 0 (got {max_memory})")
        limit = max_memory * 1e9
        source = "the limit of --max-memory"
    else:
        machine = machine_memory()
        if machine is None:
            return
        limit = MEMORY_FRACTION * machine
        source = f"{MEMORY_FRACTION:.0%} of this machine's {size_text(machine)}"
    if needed > limit:
        raise SweepError(
            f"{what} needs about {size_text(needed)} of memory, more than {size_text(limit)} "
            f"({source}); {fewer}, or raise the limit with --max-memory GB"
        )


# ---------------------------------------------------------------------------------------
# Cluster addresses

_SCHEMES = ("tcp", "tls", "ws", "wss")
_HOST_NAME = re.compile(r"^(?!-)[A-Za-z0-9_-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9_-]{1,63}(?<!-))*\.?$")
_ADDRESS_FORM = (
    "expected SCHEME://HOST:PORT, e.g. tcp://10.0.0.5:8786 (schemes: "
    + ", ".join(_SCHEMES)
    + "; a bare HOST:PORT is tcp)"
)


def check_address(address: str) -> None:
    """Refuse a Dask scheduler address that is not one, before any connection is tried.

    ``SCHEME://HOST:PORT`` (or ``HOST:PORT``, which Dask reads as tcp) with a scheme of
    ``tcp``, ``tls``, ``ws`` or ``wss``; HOST a name, an IPv4 address or an IPv6
    address in brackets; PORT 1 … 65535.  An ``inproc://`` address (a cluster in this
    process) is left to Dask.  A well-formed address of no scheduler is found out by
    :func:`connect`, within its timeout.

    Raises
    ------
    SweepError
        The address is malformed; the message names the part that is wrong.
    """
    text = str(address)
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    elif scheme == "inproc":
        return
    elif scheme not in _SCHEMES:
        raise SweepError(f"--cluster {text}: unknown scheme {scheme!r}; {_ADDRESS_FORM}")
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit():
        raise SweepError(f"--cluster {text}: no port number; {_ADDRESS_FORM}")
    if not 1 <= int(port) <= 65535:
        raise SweepError(f"--cluster {text}: port {port} is not in 1 … 65535")
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise SweepError(f"--cluster {text}: {host} is not an IPv6 address") from None
        return
    if re.fullmatch(r"[0-9.]+", host):
        # All digits and dots: an IPv4 address, not a name (no top-level domain is numeric).
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise SweepError(f"--cluster {text}: {host} is not an IPv4 address") from None
        return
    if len(host) > 253 or not _HOST_NAME.match(host):
        raise SweepError(
            f"--cluster {text}: {host!r} is not a host name or address; {_ADDRESS_FORM}"
        )


class Runner:
    """Runs tasks in this process, on a local process pool or on a Dask cluster.

    :meth:`run` yields ``(task index, outputs)`` as tasks finish, in any order. Leaving
    the ``with`` block on an exception (an interrupt included) stops the pool's worker
    processes at once, or cancels the cluster's tasks.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default 1: this process).
    cluster : str, optional
        Address of a Dask scheduler; the tasks run there.
    connect_timeout : float
        Seconds to wait for the scheduler.
    threads : int, optional
        Threads per task.
    """

    def __init__(
        self,
        workers: int | None = None,
        cluster: str | None = None,
        connect_timeout: float = 10.0,
        threads: int | None = None,
    ):
        self.workers = 1 if workers is None else int(workers)
        if self.workers < 1:
            raise SweepError(f"workers must be >= 1 (got {workers})")
        if cluster is not None:
            check_address(cluster)
        self.cluster = cluster
        self.connect_timeout = connect_timeout
        self.threads = threads
        self._client = None
        self._pool = None
        self._futures: list = []

    def __enter__(self) -> Self:
        if self.cluster is not None:
            self._client = connect(self.cluster, self.connect_timeout)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pool is not None:
            pool, self._pool = self._pool, None
            if exc_type is None:
                pool.shutdown(wait=True)
            else:
                processes = list((getattr(pool, "_processes", None) or {}).values())
                manager = getattr(pool, "_executor_manager_thread", None)
                pool.shutdown(wait=False, cancel_futures=True)
                for p in processes:
                    p.terminate()
                for p in processes:
                    p.join(5)
                # The pool's manager thread closes its wake-up pipe as it ends; left
                # running, it races the interpreter's exit hook, which writes to that
                # pipe ("Bad file descriptor" traceback after an interrupted sweep).
                if manager is not None:
                    manager.join(5)
        if self._client is not None:
            client, self._client = self._client, None
            if exc_type is not None and self._futures:
                with contextlib.suppress(Exception):
                    client.cancel(self._futures)
            with contextlib.suppress(Exception):
                client.close()

    def describe(self, n_tasks: int) -> str:
        """Where ``n_tasks`` tasks run, as the CLI prints it."""
        if self.cluster is not None:
            return f"on the Dask cluster at {self.cluster}"
        n = min(self.workers, n_tasks)
        return "in this process" if n <= 1 else f"on {n} worker processes"

    def run(
        self,
        tasks: Sequence[list[Piece]],
        keep_every: int | None,
        features: LoopFeatures | None = None,
    ) -> Iterator[tuple[int, list[dict]]]:
        """Run each task's pieces (:func:`run_pieces`); yield (task index, outputs).

        ``features``: the loop features of all the command's scenarios
        (:func:`neurotrack.batch.loop_features`), so that one compiled loop serves them.
        """
        payloads = [[(p.text, p.seeds) for p in task] for task in tasks]
        if self._client is not None:
            yield from self._run_dask(payloads, keep_every, features)
            return
        n_proc = min(self.workers, len(payloads))
        if n_proc <= 1:
            for i, payload in enumerate(payloads):
                yield i, run_pieces(payload, keep_every, self.threads, features)
            return
        yield from self._run_pool(payloads, keep_every, n_proc, features)

    def _run_pool(self, payloads, keep_every, n_proc, features):
        # One numba thread pool per process: share the cores among the processes.
        threads = self.threads or max(1, _cpu_count() // n_proc)
        self._pool = ProcessPoolExecutor(
            max_workers=n_proc,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_exit_with_parent,
            initargs=(os.getpid(),),
        )
        index = {
            self._pool.submit(run_pieces, payload, keep_every, threads, features): i
            for i, payload in enumerate(payloads)
        }
        for future in as_completed(index):
            try:
                result = future.result()
            except BrokenProcessPool:
                raise WorkerError("a worker process died (out of memory, or killed)") from None
            yield index[future], result

    def _run_dask(self, payloads, keep_every, features):
        # Dask is an optional extra (neurotrack[cluster]); connect() has imported it.
        from dask.distributed import as_completed as dask_as_completed

        token = uuid.uuid4().hex[:12]
        client = self._client
        self._futures = [
            client.submit(
                run_pieces,
                payload,
                keep_every,
                self.threads,
                features,
                key=f"neurotrack-{token}-{i}",
                pure=False,
            )
            for i, payload in enumerate(payloads)
        ]
        index = {f.key: i for i, f in enumerate(self._futures)}
        for future in dask_as_completed(self._futures, loop=client.loop):
            try:
                result = future.result()
            except Exception as exc:
                raise WorkerError(
                    f"a task failed on the cluster: {type(exc).__name__}: {exc}"
                ) from None
            yield index[future.key], result


def connect(address: str, timeout: float = 10.0):
    """A ``dask.distributed.Client`` of the scheduler at ``address`` (``tcp://HOST:PORT``).

    Raises
    ------
    SweepError
        If the address is malformed (:func:`check_address`, before Dask is imported), or
        Dask is not installed.
    WorkerError
        If the scheduler cannot be reached within ``timeout`` seconds.
    """
    check_address(address)
    try:
        # Dask is an optional extra (neurotrack[cluster]), needed only with --cluster.
        from dask.distributed import Client
    except ImportError:
        raise SweepError("--cluster needs Dask: pip install 'neurotrack[cluster]'") from None
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise WorkerError(
            f"cannot reach the Dask scheduler at {address} within "
            f"{timeout:g} s: {exc or type(exc).__name__}"
        ) from None
