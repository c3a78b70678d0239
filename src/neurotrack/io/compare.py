"""The directory of a comparison: its table, one run directory per variant and the overlay
figures, written in one piece.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

from neurotrack.atomic import atomic_directory
from neurotrack.compare import Comparison
from neurotrack.io.runs import write_run_files
from neurotrack.outputs import claim, mark
from neurotrack.plots import save_comparison_figures


def _dir_name(label: str) -> str:
    return label.replace("/", "-")


def write_comparison(
    comparison: Comparison, out_dir: str | os.PathLike, figures: bool = True, force: bool = False
) -> Path:
    """Write ``comparison.csv``, one run directory per variant and the overlay figures.

    Layout: ``out_dir/comparison.csv``; ``out_dir/<label>/`` as written by
    :func:`neurotrack.io.runs.write_run` (``/`` in a label becomes ``-``); with ``figures``,
    ``out_dir/figures/compare_*.png``; ``out_dir/neurotrack.json`` marks it.  Written
    atomically as a whole, over an absent path, an empty directory or a comparison (any
    path with ``force``; :func:`neurotrack.outputs.claim`).
    """
    rows = comparison.table()
    claim(out_dir, "comparison", force)
    with atomic_directory(out_dir) as tmp:
        mark(tmp, "comparison")
        with open(tmp / "comparison.csv", "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            for row in rows:
                writer.writerow(
                    {
                        k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                        for k, v in row.items()
                    }
                )
        for label, result in comparison.results.items():
            run_dir = tmp / _dir_name(label)
            run_dir.mkdir()
            write_run_files(result, run_dir)
        if figures:
            (tmp / "figures").mkdir()
            save_comparison_figures(comparison.results, tmp / "figures")
    return Path(out_dir)
