"""The directory of a tuned benchmark (``neurotrack benchmark --tune-budget N``).

::

    OUT/tuning/tuning.json      the manifest: marks the directory and names each
                                controller's study
    OUT/tuning/study.db         every controller's Optuna study (SQLite), written in place
                                as the trials finish: what a rerun resumes from
    OUT/tuning/tuned.json       per controller its ranges, best trial, tuned values and
                                their objective; the budget and the tuning seeds
    OUT/tuning/<label>.csv      one row per trial of that controller (as tune's trials.csv)
    OUT/tuning/history.png      each controller's objective over its trials
    OUT/benchmark.csv …         the benchmark of the tuned controllers on the benchmark's
                                seeds, as :mod:`neurotrack.io.benchmark` writes it

:func:`prepare_tuned_dir` makes the directory and its manifest before the studies and
refuses a path that is not new, empty, or a tuned benchmark of the same request;
:func:`write_tuning` writes the tuning's tables once the studies are done, each file
atomically; the benchmark's files follow with
:func:`neurotrack.io.benchmark.write_benchmark` (``in_place=True``, which keeps
``tuning/``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

from neurotrack.atomic import write_atomic
from neurotrack.experiments.tune import TuneSpec
from neurotrack.experiments.tuned import TunedController, TuningError
from neurotrack.io.benchmark import _json_ready
from neurotrack.outputs import prepare_in_place
from neurotrack.plots.style import save_figure
from neurotrack.plots.tune import figure_histories

FOLDER = "tuning"
MANIFEST = "tuning.json"
STUDY_FILE = "study.db"
KIND = "neurotrack tuned benchmark"


def default_storage(out_dir: str | os.PathLike) -> str:
    """The SQLite URL of ``OUT/tuning/study.db`` (absolute)."""
    return f"sqlite:///{(Path(out_dir) / FOLDER / STUDY_FILE).resolve()}"


def prepare_tuned_dir(
    specs: Mapping[str, TuneSpec], out_dir: str | os.PathLike, force: bool = False
) -> Path:
    """Make ``out_dir`` a tuned benchmark directory for these studies, or check that it
    is one.

    Parameters
    ----------
    specs : mapping of str to TuneSpec
    out_dir : path
    force : bool
        Remove whatever is at ``out_dir`` first (a tuned benchmark too: its studies start
        over).

    Raises
    ------
    neurotrack.outputs.OutputError
        ``out_dir`` holds something that is not a tuned benchmark (:func:`claim`).
    TuningError
        Its manifest names other studies.
    """
    studies = {label: spec.study_name for label, spec in specs.items()}
    identity = {"kind": KIND, "studies": studies}
    out, held = prepare_in_place(
        out_dir, "tuned benchmark", f"{FOLDER}/{MANIFEST}", identity, force
    )
    if held is not None and held["studies"] != studies:
        raise TuningError(
            f"--out {out}: holds a tuned benchmark of another request (suite, "
            "controllers, ranges, objective, tuning seeds or sampler seed); use "
            "another --out, or --force to start over"
        )
    return out


def write_tuning(
    record: Mapping[str, object],
    tuned: Mapping[str, TunedController],
    out_dir: str | os.PathLike,
    figures: bool = True,
) -> Path:
    """Write ``tuned.json``, each controller's trials and ``history.png`` into
    ``OUT/tuning``.

    Parameters
    ----------
    record : mapping
        ``plan.tuning`` of :func:`neurotrack.experiments.tuned.tuned_plan`.
    tuned : mapping of str to TunedController
    out_dir : path
    figures : bool
        Draw ``history.png`` too.

    Returns
    -------
    Path
        ``OUT/tuning``.
    """
    folder = Path(out_dir) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_json_ready(dict(record)), indent=2, allow_nan=False) + "\n"
    write_atomic(folder / "tuned.json", text)
    for label, t in tuned.items():
        write_atomic(folder / f"{label}.csv", t.result.trials_csv())
    if figures:
        fig = figure_histories({label: t.result.study for label, t in tuned.items()})
        try:
            save_figure(fig, folder / "history.png")
        finally:
            fig.clear()
    return folder
