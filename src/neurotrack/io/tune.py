"""The directory of a tuning study.

::

    OUT/tune.json       the manifest: marks a tune directory and names its study
    OUT/neurotrack.json the mark every output directory has (neurotrack.outputs)
    OUT/study.db        the Optuna study (SQLite), written in place as the trials finish:
                        the state a rerun of the same command resumes from
    OUT/trials.csv      one row per trial: number, state, parameters, statistics,
                        feasible, diverged runs
    OUT/summary.json    the request, the trial counts, each best point's tuning and
                        held-out figures with 95 % t intervals
    OUT/best.toml       the scenario with the tuned values, sim.seed the first held-out
                        seed: ``neurotrack run best.toml`` reproduces its held-out metrics
    OUT/figures/        history, pareto (two objectives or more), importances,
                        before_after (.png)

:func:`prepare_tune_dir` makes the directory and its manifest before the study, and
refuses a directory that is not a tune directory or holds another study;
:func:`write_tune` writes the other files once the study is validated, each atomically
(:func:`neurotrack.atomic.write_atomic`, ``figures/`` through
:func:`neurotrack.atomic.atomic_directory`).  A study without a best point (infeasible,
or every trial failed) writes ``trials.csv`` and ``summary.json`` only, and removes an
earlier ``best.toml``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from neurotrack.atomic import atomic_directory, write_atomic
from neurotrack.experiments.tune import TuneError, TuneResult, TuneSpec
from neurotrack.io.benchmark import _json_ready
from neurotrack.outputs import prepare_in_place
from neurotrack.plots import tune as tune_plots
from neurotrack.scenario import scenario_to_toml, with_overrides
from neurotrack.simulate import simulate

MANIFEST = "tune.json"
STUDY_FILE = "study.db"
FILES = ("trials.csv", "summary.json", "best.toml")
"""The files written after the study, besides ``figures/``."""


def default_storage(out_dir: str | os.PathLike) -> str:
    """The SQLite URL of ``OUT/study.db`` (absolute, so any working directory resumes it)."""
    return f"sqlite:///{(Path(out_dir) / STUDY_FILE).resolve()}"


def prepare_tune_dir(spec: TuneSpec, out_dir: str | os.PathLike, force: bool = False) -> Path:
    """Make ``out_dir`` a tune directory for ``spec``'s study, or check that it is one.

    Parameters
    ----------
    spec : TuneSpec
    out_dir : path
    force : bool
        Remove whatever is at ``out_dir`` first (a tune directory too: its study starts
        over).

    Raises
    ------
    neurotrack.outputs.OutputError
        ``out_dir`` holds something that is not a tune directory (:func:`claim`).
    TuneError
        Its manifest names another study.
    """
    identity = {"kind": "neurotrack tune", "study_name": spec.study_name}
    out, held = prepare_in_place(out_dir, "tune", MANIFEST, identity, force)
    if held is not None and held["study_name"] != spec.study_name:
        raise TuneError(
            f"--out {out}: holds the study {held['study_name']!r}, not this request's "
            f"{spec.study_name!r} (another scenario, ranges, objectives, seeds or "
            "sampler); use another --out, or --force to start over"
        )
    return out


def _save_figures(result: TuneResult, folder: Path) -> list[Path]:
    spec = result.spec
    before = after = None
    if result.best_scenario is not None:
        seed = int(spec.heldout_seeds[0])
        before = simulate(with_overrides(spec.scenario, {"sim.seed": seed}, "held-out seed"))
        after = simulate(result.best_scenario)
    return tune_plots.save_tune_figures(result.study, folder, before=before, after=after)


def summary_text(result: TuneResult, indent: int | None = 2) -> str:
    """``summary.json``'s text: the summary with non-finite numbers as null (one line
    with ``indent=None``)."""
    return json.dumps(_json_ready(result.summary()), indent=indent, allow_nan=False) + "\n"


def write_tune(result: TuneResult, out_dir: str | os.PathLike, figures: bool = True) -> Path:
    """Write ``trials.csv``, ``summary.json``, ``best.toml`` and ``figures/``.

    Parameters
    ----------
    result : neurotrack.experiments.tune.TuneResult
    out_dir : path
        Usually a directory made by :func:`prepare_tune_dir` (made if absent).
    figures : bool
        Draw ``figures/`` too (when there is a best point).

    Returns
    -------
    Path
        ``out_dir``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "trials.csv", result.trials_csv())
    write_atomic(out / "summary.json", summary_text(result))
    if result.best_scenario is None:
        (out / "best.toml").unlink(missing_ok=True)
        return out
    write_atomic(out / "best.toml", scenario_to_toml(result.best_scenario))
    if figures:
        with atomic_directory(out / "figures") as tmp:
            _save_figures(result, tmp)
    return out
