"""The record of a run: a time-major array with labelled columns, and its files.

``Result.data`` has one row per step (t_k = k·dt, k = 0 … n_steps) and the columns of
:data:`COLUMNS`:

=================  ======================================================  =========
column             meaning                                                 unit
=================  ======================================================  =========
t                  time                                                    s
x, y, theta        true pose                                               m, m, rad
v, omega           true twist                                              m/s, rad/s
x_ref … omega_ref  reference pose and twist (35, 36)                       m, rad, …
e_d, e_l, e_theta  body-frame tracking error (33)                          m, m, rad
v_cmd, omega_cmd   velocity command v_r, ω_r (45, 46 | 49, 50)             m/s, rad/s
v_cmd_dot, …       its analytic time derivative                            m/s², rad/s²
tau_r, tau_l       wheel torques after saturation (55, 56); NaN in the     N·m
                   kinematic mode, which has no dynamics
v_s                shunting neuron state (51); 0 for the conventional law  m/s
V1, V2             Lyapunov functions (52), (59) of the true errors        —
x_hat … omega_hat  what the controller sees: the estimates (the truth      m, rad, …
                   with the oracle estimator)
z_x … z_omega      the readings that reached the filters at this step;     m, rad, …
                   NaN where none came
P_xx … P_ww        diagonal of the pose and twist filter covariances       m², rad², …
                   (0 with the oracle)
nees               normalised estimation error squared of the pose         —
                   (NaN with the oracle)
nis                normalised innovation squared of a pose reading         —
                   (NaN where none came)
rejected           readings rejected by the χ² gate at this step           count
repairs            covariance repairs at this step                         count
=================  ======================================================  =========

The tracking errors e_d, e_l, e_theta are the true ones (truth against reference); the
controller computes its own from the estimates.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import secrets
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np

COLUMNS = (
    "t", "x", "y", "theta", "v", "omega",
    "x_ref", "y_ref", "theta_ref", "v_ref", "omega_ref",
    "e_d", "e_l", "e_theta",
    "v_cmd", "omega_cmd", "v_cmd_dot", "omega_cmd_dot",
    "tau_r", "tau_l", "v_s", "V1", "V2",
    "x_hat", "y_hat", "theta_hat", "v_hat", "omega_hat",
    "z_x", "z_y", "z_theta", "z_v", "z_omega",
    "P_xx", "P_yy", "P_thth", "P_vv", "P_ww",
    "nees", "nis", "rejected", "repairs",
)


@dataclass(frozen=True, eq=False)
class Result:
    """One simulated run.

    Attributes
    ----------
    scenario : neurotrack.scenario.Scenario
        The fully resolved scenario that produced the run.
    data : ndarray, shape (n_steps + 1, len(COLUMNS))
        The recorded signals, read-only; columns as :data:`COLUMNS`.
    """

    scenario: object
    data: np.ndarray

    def __post_init__(self):
        data = np.asarray(self.data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(COLUMNS):
            raise ValueError(f"data must have shape (T, {len(COLUMNS)}), got {data.shape}")
        data.flags.writeable = False
        object.__setattr__(self, "data", data)

    @property
    def columns(self) -> tuple[str, ...]:
        """Column labels of :attr:`data`."""
        return COLUMNS

    def __getitem__(self, name: str) -> np.ndarray:
        """One column by label, e.g. ``result["v_cmd"]`` (a read-only view)."""
        try:
            return self.data[:, COLUMNS.index(name)]
        except ValueError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(COLUMNS)}") from None

    @property
    def t(self) -> np.ndarray:
        """Time, s, shape (T,)."""
        return self["t"]

    def to_pandas(self):
        """The signals as a ``pandas.DataFrame`` with the columns of ``timeseries.csv``.

        Needs pandas (``pip install neurotrack[pandas]``).
        """
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("Result.to_pandas() needs pandas: pip install 'neurotrack[pandas]'"
                              ) from exc
        return pd.DataFrame(np.array(self.data), columns=list(COLUMNS))

    def metrics(self) -> dict[str, float | None]:
        """Summary numbers of the run, see :func:`neurotrack.metrics.compute_metrics`."""
        from neurotrack.metrics import compute_metrics

        return compute_metrics(self)


def json_value(x):
    """``x`` as JSON can hold it: a non-finite float (JSON has no NaN) becomes ``None``."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def temp_file_beside(path: str | os.PathLike, suffix: str) -> tuple[int, str]:
    """Create a new, empty, hidden file in the directory of ``path``, for an atomic write.

    Unlike :func:`tempfile.mkstemp` (mode 0600) the file gets the mode of any new file
    (0666 less the umask), so that it keeps ordinary permissions once renamed to ``path``.

    Parameters
    ----------
    path : path
        The file the temporary one will replace.
    suffix : str
        End of the temporary file's name.

    Returns
    -------
    fd : int
        Open descriptor, for writing.
    name : str
        Path of the temporary file.
    """
    path = Path(path)
    for _ in range(100):
        name = path.parent / f".{path.stem}.{secrets.token_hex(6)}{suffix}"
        try:
            return os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), str(name)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {path}")


@contextmanager
def atomic_file(path: str | os.PathLike, suffix: str = ".tmp"):
    """Write one file atomically: a hidden temporary beside it, then one rename.

    Yields ``(fd, name)`` of the temporary file (see :func:`temp_file_beside`; the
    caller writes through ``fd`` or by name and closes ``fd``).  When the block succeeds
    the temporary replaces ``path``; on any failure, an interrupt included, it is removed.
    A reader sees the old file or the whole new one, never a part.
    """
    fd, tmp = temp_file_beside(path, suffix)
    try:
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextmanager
def atomic_directory(out_dir: str | os.PathLike):
    """Build a directory in a fresh temporary sibling, then move it into place.

    Yields the temporary path; when the block succeeds it replaces ``out_dir`` in one
    rename (an earlier ``out_dir`` is moved aside first and then removed), so a reader
    never sees a half-written directory and a failure leaves ``out_dir`` untouched.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_run_files(result: Result, directory: Path, figures: bool = False) -> None:
    """Write a run's files into an existing directory (see :func:`write_run`)."""
    from neurotrack.scenario import scenario_to_toml

    metrics = {k: json_value(v) for k, v in result.metrics().items()}
    (directory / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    # 17 significant digits: the CSV reloads to the same float64 values bit for bit.
    np.savetxt(directory / "timeseries.csv", result.data, delimiter=",", fmt="%.17g",
               header=",".join(COLUMNS), comments="")
    (directory / "scenario.toml").write_text(scenario_to_toml(result.scenario))
    scenario = result.scenario
    if scenario.plant.kind == "mujoco":
        from neurotrack.plants.mujoco import mass_properties, scenario_mjcf

        # The robot the run drove, to open in MuJoCo's own viewer, and how its mass split.
        (directory / "robot.xml").write_text(scenario_mjcf(scenario))
        mass = mass_properties(scenario.robot, scenario.plant).to_dict()
        (directory / "plant.json").write_text(json.dumps(mass, indent=2) + "\n")
    if figures:
        from neurotrack.plots import save_figures

        (directory / "figures").mkdir()
        save_figures(result, directory / "figures")


def write_run(result: Result, out_dir: str | os.PathLike, figures: bool = False) -> Path:
    """Write ``metrics.json``, ``timeseries.csv`` and ``scenario.toml`` into ``out_dir``.

    A run on the MuJoCo plant also gets ``robot.xml``, the MJCF of the robot it drove
    (``python -m mujoco.viewer --mjcf robot.xml`` opens it), and ``plant.json``, its
    :class:`neurotrack.plants.mujoco.MassProperties`.

    All files are written into a temporary directory that then replaces ``out_dir`` in
    one rename (:func:`atomic_directory`).

    Parameters
    ----------
    result : Result
    out_dir : path
        Target directory (created, or replaced if it exists).
    figures : bool
        Also draw the figures of ``neurotrack.plots`` into ``out_dir/figures``.

    Returns
    -------
    Path
        ``out_dir``.
    """
    with atomic_directory(out_dir) as tmp:
        write_run_files(result, tmp, figures)
    return Path(out_dir)


def load_run(out_dir: str | os.PathLike) -> Result:
    """Read a run written by :func:`write_run` back into a :class:`Result`."""
    from neurotrack.scenario import load_scenario

    out = Path(out_dir)
    scenario = load_scenario(out / "scenario.toml")
    with open(out / "timeseries.csv") as fh:
        header = fh.readline().strip().split(",")
    if tuple(header) != COLUMNS:
        raise ValueError(f"{out / 'timeseries.csv'}: unexpected columns {header}")
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    return Result(scenario=scenario, data=data)
