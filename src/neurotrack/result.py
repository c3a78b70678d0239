"""The record of a run: a time-major array with labelled columns (:mod:`neurotrack.layout`).

Its files (``write_run``, ``load_run``) are written and read by :mod:`neurotrack.io.runs`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from neurotrack.layout import COLUMNS
from neurotrack.metrics import compute_metrics
from neurotrack.scenario import Scenario

__all__ = [
    "COLUMNS",
    "STATE_COLUMNS",
    "Result",
    "record_problem",
]

STATE_COLUMNS = ("t", "x", "y", "theta", "v", "omega", "v_s")
"""The columns finite in every row of a completed run: time and the loop's state, which
the loop stops on (and :func:`neurotrack.simulate` refuses) as soon as it is not finite."""


def record_problem(
    scenario: Scenario, data: np.ndarray, first_line: int | None = None
) -> str | None:
    """What makes ``data`` not the record of a completed run of ``scenario``, or None.

    A completed run has ``scenario.n_steps + 1`` rows, row k at t = k·dt, and finite
    :data:`STATE_COLUMNS` in every row; other columns may hold NaN (no reading at a step,
    no torque in the kinematic mode).  This is what a run read back from files must pass
    before it is drawn: a table cut short, padded, reordered or with blanked rows would
    otherwise be drawn in part.

    Parameters
    ----------
    scenario : Scenario
        The scenario said to have produced the run.
    data : ndarray, shape (T, len(COLUMNS))
    first_line : int, optional
        The line of a file that holds row 0: rows are then named by their line.

    Returns
    -------
    str or None
        One sentence naming the first row at fault (row k counted from 0, or its line)
        and the column, or None when ``data`` fits.
    """

    def where(k: int) -> str:
        return f"row {k:,}" if first_line is None else f"line {first_line + k:,}"

    if data.ndim != 2 or data.shape[1] != len(COLUMNS):
        return f"has shape {data.shape}, not (rows, {len(COLUMNS)})"
    dt, rows = scenario.sim.dt, scenario.n_steps + 1
    if data.shape[0] != rows:
        return (
            f"has {data.shape[0]:,} rows, but its scenario ({scenario.sim.duration:g} s at "
            f"sim.dt = {dt:g} s) records {rows:,}: the table is cut short, padded or from "
            "another run"
        )
    state = data[:, [COLUMNS.index(c) for c in STATE_COLUMNS]]
    finite = np.isfinite(state)
    if not finite.all():
        k = int(np.flatnonzero(~finite.all(axis=1))[0])
        if np.isnan(data[k]).all():
            return f"{where(k)} is empty (every value NaN)"
        column = STATE_COLUMNS[int(np.flatnonzero(~finite[k])[0])]
        return (
            f"{where(k)} has {column} = {state[k, STATE_COLUMNS.index(column)]}; "
            f"{', '.join(STATE_COLUMNS)} are finite in every row of a run"
        )
    # t_k = k·dt exactly as the loop computes it; the tolerance admits a table rewritten
    # with fewer digits, but not a row missing, repeated or out of place (a shift of dt).
    expected = np.arange(rows) * dt
    off = np.flatnonzero(np.abs(data[:, COLUMNS.index("t")] - expected) > 1e-6 * dt)
    if off.size:
        k = int(off[0])
        return (
            f"{where(k)} has t = {data[k, COLUMNS.index('t')]:.9g} s where the run is at "
            f"{expected[k]:.9g} s (sim.dt = {dt:g} s): rows are missing, repeated or out "
            "of order"
        )
    return None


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

    scenario: Scenario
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
            # pandas is an optional extra, loaded only when asked for.
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "Result.to_pandas() needs pandas: pip install 'neurotrack[pandas]'"
            ) from exc
        return pd.DataFrame(np.array(self.data), columns=list(COLUMNS))

    def metrics(self) -> dict[str, float | None]:
        """Summary numbers of the run, see :func:`neurotrack.metrics.compute_metrics`."""
        return compute_metrics(self)
