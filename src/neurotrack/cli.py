"""The ``neurotrack`` command line: parsing, progress and files; no math.

Exit codes: 0 success, 1 the simulation failed (diverged) or its results could not be
written, 2 the command line or the scenario is invalid (nothing is written then).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from neurotrack.scenario import (
    Scenario,
    ScenarioError,
    StabilityWarning,
    load_scenario,
    parse_set,
    preset_description,
    preset_names,
)

app = typer.Typer(pretty_exceptions_enable=False, no_args_is_help=True, add_completion=False)


def _fail(message: str, code: int) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def _load(scenario: str, sets: Sequence[str], seed: int | None) -> Scenario:
    """Load and validate the scenario, printing stability warnings as one-liners."""
    overrides = parse_set(sets)
    if seed is not None:
        overrides["sim.seed"] = seed
    with warnings.catch_warnings(record=True) as caught:
        # "always": a second run in the same process must warn again.
        warnings.simplefilter("always", StabilityWarning)
        loaded = load_scenario(scenario, overrides)
    for w in caught:
        if issubclass(w.category, StabilityWarning):
            typer.echo(f"warning: {w.message}", err=True)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return loaded


def _json_safe(value: Any) -> Any:
    # JSON has no NaN or infinity; null is what metrics.json (write_run) writes too.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _format_value(value: float | None) -> str:
    return "—" if value is None else f"{value:.6g}"


@app.command()
def run(
    scenario: Annotated[
        str, typer.Argument(help="Preset name (see `neurotrack list`) or path to a .toml file.")
    ] = "report",
    out: Annotated[
        Optional[Path],
        typer.Option("--out", help="Output directory (default: out/<scenario name>)."),
    ] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Override sim.seed.")] = None,
    sets: Annotated[
        Optional[list[str]],
        typer.Option(
            "--set",
            metavar="KEY=VALUE",
            help="Override one setting, e.g. --set robot.mass=12 (repeatable; VALUE is TOML).",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print no results.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print only the metrics, as one JSON object.")
    ] = False,
) -> None:
    """Simulate one scenario and write metrics.json, timeseries.csv and scenario.toml."""
    try:
        loaded = _load(scenario, sets or [], seed)
    except ScenarioError as exc:
        raise _fail(str(exc), 2) from None
    out_dir = out if out is not None else Path("out") / loaded.name

    # Imported here so that `list` and every validation error work without the kernel.
    from neurotrack.result import write_run
    from neurotrack.simulate import SimulationError, simulate

    try:
        if quiet or as_json:
            result = simulate(loaded)
        else:
            status = "simulating… (a first run compiles the kernel, ~20 s)"
            with Console(stderr=True).status(status):
                result = simulate(loaded)
    except SimulationError as exc:
        raise _fail(str(exc), 1) from None
    try:
        write_run(result, out_dir)
    except OSError as exc:
        raise _fail(f"cannot write the results to {out_dir}: {exc.strerror or exc}", 1) from None

    metrics = result.metrics()
    if as_json:
        typer.echo(json.dumps({name: _json_safe(v) for name, v in metrics.items()}))
    elif not quiet:
        from neurotrack.metrics import METRIC_UNITS

        table = Table(title=f"{loaded.name}: metrics")
        table.add_column("metric")
        table.add_column("value", justify="right")
        table.add_column("unit")
        for name, value in metrics.items():
            table.add_row(Text(name), Text(_format_value(value)), Text(METRIC_UNITS.get(name, "")))
        Console().print(table)
        typer.echo(f"results written to {out_dir}", err=True)


@app.command("list")
def list_presets() -> None:
    """List the shipped presets with their descriptions."""
    table = Table(box=None, show_header=True)
    table.add_column("preset")
    table.add_column("description")
    try:
        for name in preset_names():
            table.add_row(Text(name), Text(preset_description(name)))
    except ScenarioError as exc:
        raise _fail(str(exc), 2) from None
    Console().print(table)


def main() -> None:
    """Entry point of the ``neurotrack`` console script."""
    app()


if __name__ == "__main__":
    main()
