"""The directory of one run: ``metrics.json``, ``timeseries.csv``, ``scenario.toml`` (and
for a MuJoCo run ``robot.xml`` and ``plant.json``, optionally ``figures/``); written in one
piece and read back into a :class:`neurotrack.result.Result`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from neurotrack.atomic import atomic_directory, json_value
from neurotrack.layout import COLUMNS
from neurotrack.outputs import claim, mark
from neurotrack.plants.mujoco_model import mass_properties, scenario_mjcf
from neurotrack.plots import save_figures
from neurotrack.result import Result
from neurotrack.scenario import load_scenario, scenario_to_toml


def write_run_files(result: Result, directory: Path, figures: bool = False) -> None:
    """Write a run's files into an existing directory (see :func:`write_run`)."""
    metrics = {k: json_value(v) for k, v in result.metrics().items()}
    (directory / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    # 17 significant digits: the CSV reloads to the same float64 values bit for bit.
    np.savetxt(
        directory / "timeseries.csv",
        result.data,
        delimiter=",",
        fmt="%.17g",
        header=",".join(COLUMNS),
        comments="",
        encoding="utf-8",
    )
    (directory / "scenario.toml").write_text(scenario_to_toml(result.scenario), encoding="utf-8")
    scenario = result.scenario
    if scenario.plant.kind == "mujoco":
        # The robot the run drove, to open in MuJoCo's own viewer, and how its mass split.
        (directory / "robot.xml").write_text(scenario_mjcf(scenario), encoding="utf-8")
        mass = mass_properties(scenario.robot, scenario.plant).to_dict()
        (directory / "plant.json").write_text(json.dumps(mass, indent=2) + "\n", encoding="utf-8")
    if figures:
        (directory / "figures").mkdir()
        save_figures(result, directory / "figures")


def write_run(
    result: Result, out_dir: str | os.PathLike, figures: bool = False, force: bool = False
) -> Path:
    """Write ``metrics.json``, ``timeseries.csv`` and ``scenario.toml`` into ``out_dir``.

    A run on the MuJoCo plant also gets ``robot.xml``, the MJCF of the robot it drove
    (``python -m mujoco.viewer --mjcf robot.xml`` opens it), and ``plant.json``, its
    :class:`neurotrack.plants.mujoco.MassProperties`.

    All files are written into a temporary directory that then replaces ``out_dir`` in
    one rename (:func:`neurotrack.atomic.atomic_directory`), with ``neurotrack.json``,
    the mark of a run directory (:mod:`neurotrack.outputs`).

    Parameters
    ----------
    result : Result
    out_dir : path
        Target directory: created, or replaced if it is an empty directory or a run
        directory.
    figures : bool
        Also draw the figures of ``neurotrack.plots`` into ``out_dir/figures``.
    force : bool
        Replace whatever is at ``out_dir`` (see :func:`neurotrack.outputs.claim`).

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    neurotrack.outputs.OutputError
        ``out_dir`` holds something else and ``force`` is not set.
    """
    claim(out_dir, "run", force)
    with atomic_directory(out_dir) as tmp:
        write_run_files(result, tmp, figures)
        mark(tmp, "run")
    return Path(out_dir)


def load_run(out_dir: str | os.PathLike) -> Result:
    """Read a run written by :func:`write_run` back into a :class:`Result`."""
    out = Path(out_dir)
    scenario = load_scenario(out / "scenario.toml")
    with open(out / "timeseries.csv", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if tuple(header) != COLUMNS:
        raise ValueError(f"{out / 'timeseries.csv'}: unexpected columns {header}")
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    return Result(scenario=scenario, data=data)
