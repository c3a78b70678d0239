"""The ``neurotrack`` command line: parsing, progress and files; no math.

Exit codes: 0 success; 1 the simulation failed (diverged), its results could not be
written, or a cluster's workers failed; 2 the command line or the scenario is invalid
(nothing is written then); 130 / 143 a sweep interrupted by Ctrl-C / SIGTERM (its
finished cells are kept; run the same command again to resume).  The mapping from the
package's errors (:mod:`neurotrack.errors`) to these codes is :func:`_exit_codes`, used by
every command.

The commands import the compiled layers (simulate, batch, experiments, figures) inside
their bodies, the one place in the package where imports are deferred: ``list``, ``show``
and ``validate`` then never import numba or matplotlib, and answer at once.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import signal
import threading
import warnings
from collections.abc import Iterator, Sequence
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from neurotrack.atomic import atomic_directory, json_value
from neurotrack.errors import InputError, RunError
from neurotrack.layout import METRIC_UNITS
from neurotrack.outputs import check_path, claim
from neurotrack.plants.mujoco_model import INSTALL
from neurotrack.scenario import (
    PlantWarning,
    Scenario,
    StabilityWarning,
    load_scenario,
    parse_set,
    preset_description,
    preset_names,
    preset_text,
    value_text,
)

app = typer.Typer(pretty_exceptions_enable=False, no_args_is_help=True, add_completion=False)


def _fail(message: str, code: int) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


@contextlib.contextmanager
def _exit_codes(out_dir: Path | None = None) -> Iterator[None]:
    """The one mapping of the package's errors to a message and an exit status.

    Bad input (:class:`neurotrack.errors.InputError`) is status 2, a failed run
    (:class:`neurotrack.errors.RunError`) status 1; with ``out_dir``, a file system that
    refuses the results is status 1 too.  One line on stderr, no traceback.
    """
    try:
        yield
    except InputError as exc:
        raise _fail(str(exc), 2) from None
    except RunError as exc:
        raise _fail(str(exc), 1) from None
    except OSError as exc:
        if out_dir is None:
            raise
        raise _fail(f"cannot write the results to {out_dir}: {exc.strerror or exc}", 1) from None


@contextlib.contextmanager
def _warnings_to_stderr() -> Iterator[None]:
    """Print the scenario's stability and plant warnings as one-liners, each message once."""
    with warnings.catch_warnings(record=True) as caught:
        # "always": a second run in the same process must warn again.
        warnings.simplefilter("always", StabilityWarning)
        warnings.simplefilter("always", PlantWarning)
        yield
    ours = [w for w in caught if issubclass(w.category, (StabilityWarning, PlantWarning))]
    for message in dict.fromkeys(str(w.message) for w in ours):
        typer.echo(f"warning: {message}", err=True)
    for w in caught:
        if w not in ours:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _overrides(sets: Sequence[str], seed: int | None) -> dict[str, object]:
    overrides = parse_set(sets)
    if seed is not None:
        overrides["sim.seed"] = seed
    return overrides


def _load(scenario: str, sets: Sequence[str], seed: int | None) -> Scenario:
    """Load and validate the scenario (exit 2 if invalid), printing its warnings."""
    with _exit_codes(), _warnings_to_stderr():
        loaded = load_scenario(scenario, _overrides(sets, seed))
    _require_physics([loaded])
    return loaded


def _require_physics(scenarios: Sequence[Scenario]) -> None:
    """Refuse, with the install command, a MuJoCo scenario without the MuJoCo package."""
    if (
        any(s.plant.kind == "mujoco" for s in scenarios)
        and importlib.util.find_spec("mujoco") is None
    ):
        raise _fail(
            f'plant.kind = "mujoco" needs the MuJoCo package; install it with '
            f'{INSTALL} (allowed without it: plant.kind = "ideal")',
            2,
        )


def _format_value(value: object) -> str:
    return "—" if value is None else f"{value:.6g}"


def _progress(enabled: bool) -> Progress:
    """A transient progress display on stderr, shown only on a terminal."""
    console = Console(stderr=True)
    return Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
        disable=not (enabled and console.is_terminal),
    )


def _metrics_table(title: str, metrics: dict[str, Any]) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, value in metrics.items():
        table.add_row(Text(name), Text(_format_value(value)), Text(METRIC_UNITS.get(name, "")))
    return table


Sets = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override one setting, e.g. --set robot.mass=12 (repeatable; VALUE is TOML).",
    ),
]
Seed = Annotated[
    int | None, typer.Option("--seed", help="Override sim.seed (an integer, 0 <= seed < 2**62).")
]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="Print no results.")]
Force = Annotated[
    bool,
    typer.Option(
        "--force",
        help="Replace what is at --out even when it is not this command's kind of output "
        "(a directory of yours, a file, another kind of output). Without it only a new "
        "path, an empty directory or this command's own output is replaced.",
    ),
]
AsJson = Annotated[bool, typer.Option("--json", help="Print only the results, as JSON.")]
NoPlots = Annotated[bool, typer.Option("--no-plots", help="Do not draw the figures.")]
ScenarioArg = Annotated[
    str, typer.Argument(help="Preset name (see `neurotrack list`) or path to a .toml file.")
]


@app.command()
def run(
    scenario: ScenarioArg = "report",
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output directory (default: out/<scenario name>)."),
    ] = None,
    seed: Seed = None,
    sets: Sets = None,
    no_plots: NoPlots = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
    force: Force = False,
) -> None:
    """Simulate one scenario; write metrics.json, timeseries.csv, scenario.toml, figures/."""
    loaded = _load(scenario, sets or [], seed)
    out_dir = out if out is not None else Path("out") / loaded.name
    with _exit_codes():
        claim(out_dir, "run", force)
    from neurotrack.io.runs import write_run
    from neurotrack.simulate import simulate

    with (
        _interrupts(out_dir),
        _progress(not (quiet or as_json)) as progress,
        _exit_codes(out_dir),
    ):
        task = progress.add_task("simulating (a first run compiles the kernel, ~20 s)", total=2)
        result = simulate(loaded)
        progress.update(
            task, advance=1, description="writing results" + ("" if no_plots else " and figures")
        )
        write_run(result, out_dir, figures=not no_plots, force=force)
        progress.update(task, advance=1)

    metrics = result.metrics()
    if as_json:
        typer.echo(json.dumps({name: json_value(v) for name, v in metrics.items()}))
    elif not quiet:
        Console().print(_metrics_table(f"{loaded.name}: metrics", metrics))
        typer.echo(f"results written to {out_dir}", err=True)


def _load_run(run_dir: Path):
    from neurotrack.io.runs import load_run

    if not (run_dir / "timeseries.csv").is_file() or not (run_dir / "scenario.toml").is_file():
        raise _fail(
            f"{run_dir}: not a run directory (expected timeseries.csv and "
            "scenario.toml, as written by `neurotrack run`)",
            2,
        )
    try:
        with _exit_codes():
            return load_run(run_dir)
    except ValueError as exc:
        # A malformed table: numpy's message, said of the run directory.
        raise _fail(f"{run_dir}: {exc}", 2) from None


def _check_figures_dir(folder: Path, force: bool) -> None:
    """``plot`` replaces RUN_DIR/figures only when it is absent or holds nothing but
    PNG files (the figures it draws), unless --force."""
    if force or not (folder.exists() or folder.is_symlink()):
        return
    if folder.is_symlink() or not folder.is_dir():
        raise _fail(f"{folder}: is not a directory of figures; add --force to replace it", 2)
    others = sorted(
        p.name for p in folder.iterdir() if not (p.is_file() and p.suffix.lower() == ".png")
    )
    if others:
        shown = ", ".join(others[:3]) + (", …" if len(others) > 3 else "")
        raise _fail(
            f"{folder}: holds files that are not figures ({shown}); move them, or add "
            "--force to replace the directory",
            2,
        )


@app.command()
def plot(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by `neurotrack run`.")],
    force: Annotated[
        bool,
        typer.Option(
            "--force", help="Replace RUN_DIR/figures even when it holds files other than PNGs."
        ),
    ] = False,
) -> None:
    """Redraw a run's figures into RUN_DIR/figures from its saved results."""
    result = _load_run(run_dir)
    folder = run_dir / "figures"
    _check_figures_dir(folder, force)
    from neurotrack.plots import save_figures

    with _interrupts(folder), _exit_codes(folder), atomic_directory(folder) as tmp:
        paths = save_figures(result, tmp)
    typer.echo(f"{len(paths)} figures written to {folder}", err=True)


class Engine(StrEnum):
    """What draws the frames of `neurotrack animate`."""

    matplotlib = "matplotlib"
    mujoco = "mujoco"


@app.command()
def animate(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by `neurotrack run`.")],
    out: Annotated[
        Path, typer.Option("--out", help="Output file, .gif (or .mp4 where ffmpeg is installed).")
    ] = Path("run.gif"),
    fps: Annotated[int, typer.Option("--fps", min=1, max=60, help="Frames per second.")] = 20,
    frames: Annotated[
        int, typer.Option("--frames", min=2, max=2000, help="Largest number of frames.")
    ] = 200,
    engine: Annotated[
        Engine,
        typer.Option(
            "--engine",
            help="matplotlib: plan view with the estimate and its uncertainty; "
            "mujoco: the run replayed in the MuJoCo scene, rendered offscreen "
            "(needs the physics extra; on Linux MUJOCO_GL=egl if unset).",
        ),
    ] = Engine.matplotlib,
    width: Annotated[
        int | None,
        typer.Option(
            "--width", min=16, help="Frame width in pixels, --engine mujoco only (default 640)."
        ),
    ] = None,
    height: Annotated[
        int | None,
        typer.Option(
            "--height", min=16, help="Frame height in pixels, --engine mujoco only (default 480)."
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace the file at --out if it exists.")
    ] = False,
) -> None:
    """Animate a saved run: a plan view of the robot, the reference, the estimate and its
    uncertainty, or with --engine mujoco the run replayed in the MuJoCo scene."""
    with _exit_codes():
        check_path(out)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise _fail(f"--out {out}: the file must end in .gif or .mp4", 2)
    if out.is_dir():
        raise _fail(f"--out {out}: is a directory; give a file name ending in .gif or .mp4", 2)
    if (out.exists() or out.is_symlink()) and not force:
        raise _fail(f"--out {out}: the file exists; add --force to replace it", 2)
    if engine is Engine.matplotlib and (width is not None or height is not None):
        raise _fail(
            "--width and --height apply to --engine mujoco only (the matplotlib "
            "frames have a fixed size)",
            2,
        )
    result = _load_run(run_dir)
    from neurotrack.animation import animate as draw

    errors: tuple[type[Exception], ...] = (ValueError,)
    if engine is Engine.mujoco:
        from neurotrack.render import RenderError

        errors = (ValueError, ImportError, RenderError)
    try:
        with _interrupts(out), _exit_codes(out):
            n = draw(
                result,
                out,
                engine=engine.value,
                fps=fps,
                max_frames=frames,
                width=width,
                height=height,
            )
    except errors as exc:
        raise _fail(str(exc), 2) from None
    typer.echo(f"{n} frames written to {out}", err=True)


class BagFormat(StrEnum):
    """What `neurotrack export` writes."""

    mcap = "mcap"
    rosbag2 = "rosbag2"


@app.command()
def export(
    run_dir: Annotated[Path, typer.Argument(help="A directory written by `neurotrack run`.")],
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="The bag: a file ending in .mcap, or with --format rosbag2 a directory."
        ),
    ],
    fmt: Annotated[
        BagFormat,
        typer.Option(
            "--format",
            help="mcap: one MCAP file (Foxglove, ros2 bag, rosbags read it); rosbag2: a "
            "bag directory, metadata.yaml and its MCAP storage file.",
        ),
    ] = BagFormat.mcap,
    start_ns: Annotated[
        int, typer.Option("--start-ns", min=0, help="ROS time of the run's t = 0, ns.")
    ] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace what is at --out.")] = False,
) -> None:
    """Export a saved run as a ROS 2 bag (needs the ros extra): truth, estimate, readings,
    commands, torques, reference and tf; topics in docs/ros2_bags.md."""
    from neurotrack.io.bags import check_out, require_rosbags, write_bag

    with _exit_codes():
        require_rosbags()
        check_out(out, fmt.value, force, keep=run_dir)
    result = _load_run(run_dir)
    with _interrupts(out), _exit_codes(out):
        counts = write_bag(result, out, fmt.value, force=force, start_ns=start_ns)
    total = sum(counts.values())
    typer.echo(f"{total} messages on {len(counts)} topics written to {out}", err=True)


class Initial(StrEnum):
    """Where `neurotrack replay` starts the filters."""

    scenario = "scenario"
    seed = "seed"


@app.command()
def replay(
    bag: Annotated[Path, typer.Argument(help="A ROS 2 bag: an .mcap file or a bag directory.")],
    scenario: Annotated[
        str,
        typer.Option(
            "--scenario",
            help="Preset or .toml: the robot, estimator, controller, reference and duration.",
        ),
    ],
    twist_topic: Annotated[
        str, typer.Option("--twist-topic", help="The twist readings (Odometry or Twist*).")
    ] = "/sensors/twist",
    pose_topic: Annotated[
        str, typer.Option("--pose-topic", help="The pose readings (Odometry or Pose*).")
    ] = "/sensors/pose",
    truth_topic: Annotated[
        str,
        typer.Option("--truth-topic", help="The robot's ground truth (an Odometry topic)."),
    ] = "/ground_truth/odom",
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            metavar="PATH_OR_TOPIC",
            help="The reference the robot followed: a scenario .toml whose [reference] is "
            "used, or a pose topic of the bag (e.g. /reference/pose) whose poses over time "
            "become a timed waypoints reference. Default: the scenario's.",
        ),
    ] = None,
    start_ns: Annotated[
        int, typer.Option("--start-ns", min=0, help="ROS time of the record's t = 0, ns.")
    ] = 0,
    initial: Annotated[
        Initial,
        typer.Option(
            "--initial",
            help="The filters' initial estimate: scenario (estimator.initial_pose, or the "
            "true initial state) or seed (a simulated run's: drawn from sim.seed, for a bag "
            "made by `neurotrack export`).",
        ),
    ] = Initial.scenario,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output run directory (default: out/<scenario name>-replay)."),
    ] = None,
    sets: Sets = None,
    no_plots: NoPlots = False,
    quiet: Quiet = False,
    force: Force = False,
) -> None:
    """Score a recorded run: the scenario's estimator and controller over a bag's readings,
    written as a run directory (metrics, timeseries, figures) that plot and animate read."""
    loaded = _load(scenario, sets or [], None)
    out_dir = out if out is not None else Path("out") / f"{loaded.name}-replay"
    from neurotrack.io.bags import read_series, require_rosbags
    from neurotrack.io.runs import write_run
    from neurotrack.replay import (
        Series,
        drawn_initial_estimate,
        with_recorded_reference,
        with_reference,
    )
    from neurotrack.replay import replay as run_replay

    with _exit_codes():
        require_rosbags()
        claim(out_dir, "run", force)
        if reference is not None and reference.endswith(".toml"):
            loaded = with_reference(loaded, load_scenario(reference).reference)
        elif reference is not None:
            poses = read_series(bag, {reference: "pose"})[reference]
            loaded = with_recorded_reference(
                loaded, Series.from_ns(poses.stamp_ns, poses.values, start_ns)
            )
        readings = read_series(bag, {twist_topic: "twist", pose_topic: "pose"})
        truth_pose = read_series(bag, {truth_topic: "pose"})[truth_topic]
        truth_twist = read_series(bag, {truth_topic: "twist"})[truth_topic]

        def series(s) -> Series:
            return Series.from_ns(s.log_ns, s.values, start_ns, s.stamp_ns)

        start = drawn_initial_estimate(loaded) if initial is Initial.seed else (None, None)
        result = run_replay(
            loaded,
            series(readings[twist_topic]),
            series(readings[pose_topic]),
            series(truth_pose),
            series(truth_twist),
            pose0=start[0],
            twist0=start[1],
        )
    with _interrupts(out_dir), _exit_codes(out_dir):
        write_run(result, out_dir, figures=not no_plots, force=force)
    if not quiet:
        Console().print(_metrics_table(f"{loaded.name}: replay of {bag}", result.metrics()))
        typer.echo(f"results written to {out_dir}", err=True)


@app.command()
def show(
    preset: Annotated[str, typer.Argument(help="A preset name (see `neurotrack list`).")],
) -> None:
    """Print a preset as TOML, comments included, to copy and edit."""
    with _exit_codes():
        typer.echo(preset_text(preset), nl=False)


@app.command()
def validate(
    file: Annotated[Path, typer.Argument(help="A scenario .toml file.")],
    sets: Sets = None,
) -> None:
    """Check a scenario file (and overrides) without running it."""
    loaded = _load(str(file), sets or [], None)
    typer.echo(f"{file}: valid scenario {loaded.name!r} ({loaded.n_steps} steps)")


def _split(text: str | None) -> list[str] | None:
    return None if text is None else text.split(",")


@app.command()
def compare(
    scenario: ScenarioArg = "report",
    controllers: Annotated[
        str | None,
        typer.Option("--controllers", help="Comma-separated: bioinspired,conventional."),
    ] = None,
    estimators: Annotated[
        str | None, typer.Option("--estimators", help="Comma-separated: ukf,ekf,oracle.")
    ] = None,
    plants: Annotated[
        str | None,
        typer.Option(
            "--plants", help='Comma-separated: ideal,mujoco (mujoco needs "neurotrack[physics]").'
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output directory (default: out/<scenario name>-compare)."),
    ] = None,
    seed: Seed = None,
    sets: Sets = None,
    no_plots: NoPlots = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
    force: Force = False,
) -> None:
    """Run one scenario under several controllers, estimators or plants, with identical noise."""
    from neurotrack.compare import compare as run_all
    from neurotrack.compare import variants
    from neurotrack.io.compare import write_comparison

    loaded = _load(scenario, sets or [], seed)
    with _exit_codes():
        runs = variants(loaded, _split(controllers), _split(estimators), _split(plants))
    _require_physics(list(runs.values()))
    out_dir = out if out is not None else Path("out") / f"{loaded.name}-compare"
    with _exit_codes():
        claim(out_dir, "comparison", force)
    with (
        _interrupts(out_dir),
        _progress(not (quiet or as_json)) as progress,
        _exit_codes(out_dir),
    ):
        task = progress.add_task("simulating", total=len(runs) + 1)
        comparison = run_all(
            loaded,
            _split(controllers),
            _split(estimators),
            on_run=lambda label: progress.advance(task),
            plants=_split(plants),
        )
        progress.update(task, description="writing results")
        write_comparison(comparison, out_dir, figures=not no_plots, force=force)
        progress.advance(task)
    rows = comparison.table()
    if as_json:
        typer.echo(json.dumps([{k: json_value(v) for k, v in row.items()} for row in rows]))
    elif not quiet:
        table = Table(title=f"{loaded.name}: comparison (same seed, same noise)")
        table.add_column("metric")
        for row in rows:
            table.add_column(str(row["label"]), justify="right")
        table.add_column("unit")
        for name in rows[0]:
            if name == "label":
                continue
            table.add_row(
                Text(name),
                *(Text(_format_value(row[name])) for row in rows),
                Text(METRIC_UNITS.get(name, "")),
            )
        Console().print(table)
        typer.echo(f"results written to {out_dir}", err=True)


@app.command("list")
def list_presets() -> None:
    """List the shipped presets with their descriptions."""
    table = Table(box=None, show_header=True)
    table.add_column("preset")
    table.add_column("description")
    with _exit_codes():
        for name in preset_names():
            table.add_row(Text(name), Text(preset_description(name)))
    Console().print(table)


# ---------------------------------------------------------------- Monte Carlo and sweeps


class _Interrupted(BaseException):
    """SIGTERM, raised in the main thread like Ctrl-C."""


@contextlib.contextmanager
def _interruptible():
    """Turn SIGTERM into an exception, so that a terminated Monte Carlo or sweep removes
    its temporary files and stops its worker processes like an interrupted one."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _interrupts(out: Path) -> Iterator[None]:
    """SIGTERM and Ctrl-C during a command that writes ``out`` in one piece: the writer
    removes its temporary files, ``out`` keeps what it held, and the command says so."""
    try:
        with _interruptible():
            yield
    except (_Interrupted, KeyboardInterrupt) as exc:
        code = 143 if isinstance(exc, _Interrupted) else 130
        raise _fail(f"interrupted; nothing was written to {out}", code) from None


def _check_cluster(cluster: str | None) -> None:
    """A --cluster address that is not one is refused before any planning or tuning."""
    if cluster is not None:
        from neurotrack.experiments.executor import check_address

        with _exit_codes():
            check_address(cluster)


Workers = Annotated[
    int | None,
    typer.Option(
        "--workers",
        min=1,
        help="Local worker processes. The default, 1, runs in this "
        "process, with a thread on every core. Results do "
        "not depend on it.",
    ),
]
Chunk = Annotated[
    int,
    typer.Option(
        "--chunk", min=1, help="Largest number of robots per task. Results do not depend on it."
    ),
]
MaxMemory = Annotated[
    float | None,
    typer.Option(
        "--max-memory",
        metavar="GB",
        help="Refuse the request when its memory estimate is above GB gigabytes "
        "(default: 75% of this machine's memory).",
    ),
]


def _wide_console() -> Console:
    # Piped or redirected, a table of many columns need not fit 80 characters.
    console = Console()
    return console if console.is_terminal else Console(width=160)


@app.command()
def montecarlo(
    scenario: ScenarioArg = "report",
    runs: Annotated[
        int,
        typer.Option(
            "--runs", min=1, help="Number of runs, with seeds sim.seed, sim.seed + 1, ..."
        ),
    ] = 100,
    workers: Workers = None,
    chunk: Chunk = 256,
    max_memory: MaxMemory = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output directory (default: out/<scenario name>-montecarlo)."),
    ] = None,
    seed: Seed = None,
    sets: Sets = None,
    no_plots: NoPlots = False,
    quiet: Quiet = False,
    as_json: AsJson = False,
    force: Force = False,
) -> None:
    """Run one scenario over many seeds; write runs.csv, summary.json, bands.csv, figures/.

    Run i has seed sim.seed + i: the metrics of `neurotrack run --seed` with that seed.
    """
    loaded = _load(scenario, sets or [], seed)
    out_dir = out if out is not None else Path("out") / f"{loaded.name}-montecarlo"
    with _exit_codes():
        claim(out_dir, "montecarlo", force)
    from neurotrack.experiments import run_montecarlo
    from neurotrack.io.experiments import write_montecarlo

    try:
        with _interruptible(), _progress(not (quiet or as_json)) as progress, _exit_codes(out_dir):
            task = progress.add_task(
                f"simulating {runs} runs (a first run compiles the batch kernel, ~20 s)",
                total=runs + 1,
            )
            mc = run_montecarlo(
                loaded,
                runs,
                workers=workers,
                chunk=chunk,
                on_progress=lambda n: progress.advance(task, n),
                max_memory=max_memory,
            )
            progress.update(
                task, description="writing results" + ("" if no_plots else " and figures")
            )
            write_montecarlo(mc, out_dir, figures=not no_plots, force=force)
            progress.advance(task)
    except (_Interrupted, KeyboardInterrupt) as exc:
        code = 143 if isinstance(exc, _Interrupted) else 130
        raise _fail(f"interrupted; nothing was written to {out_dir}", code) from None

    summary = mc.summary()
    diverged = summary["diverged"]
    if diverged:
        typer.echo(
            f"warning: {diverged} of {runs} runs diverged; their metrics are empty in "
            "runs.csv and left out of the statistics",
            err=True,
        )
    if as_json:
        metrics = {
            name: {k: json_value(v) for k, v in stats.items()}
            for name, stats in summary["metrics"].items()
        }
        typer.echo(json.dumps({**summary, "metrics": metrics}))
    elif not quiet:
        table = Table(
            title=f"{loaded.name}: {runs} runs, seeds {int(mc.seeds[0])}–{int(mc.seeds[-1])}"
        )
        for column in ("metric", "mean", "std", "p5", "p50", "p95", "unit"):
            table.add_column(column, justify="left" if column in ("metric", "unit") else "right")
        for name, stats in summary["metrics"].items():
            table.add_row(
                Text(name),
                *(
                    Text(_format_value(json_value(stats[s])))
                    for s in ("mean", "std", "p5", "p50", "p95")
                ),
                Text(stats["unit"]),
            )
        _wide_console().print(table)
        typer.echo(f"results written to {out_dir}", err=True)


@app.command()
def sweep(
    scenario: ScenarioArg = "report",
    grids: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            metavar="KEY=V1,V2,...",
            help="One axis of the grid, e.g. --grid controller.c1=1,3,10 (repeatable; each "
            "value is TOML, as for --set). The cells are every combination.",
        ),
    ] = None,
    runs_per_cell: Annotated[
        int,
        typer.Option(
            "--runs-per-cell",
            min=1,
            help="Runs per cell. Every cell runs the same seeds sim.seed, sim.seed + 1, ... "
            "(common random numbers).",
        ),
    ] = 32,
    workers: Workers = None,
    chunk: Chunk = 256,
    cluster: Annotated[
        str | None,
        typer.Option(
            "--cluster",
            metavar="ADDRESS",
            help="Run the tasks on the Dask cluster whose scheduler is at ADDRESS, e.g. "
            "tcp://10.0.0.5:8786 (pip install 'neurotrack\\[cluster]'; the workers need "
            "neurotrack installed too).",
        ),
    ] = None,
    connect_timeout: Annotated[
        float,
        typer.Option(
            "--connect-timeout", min=0.1, help="Seconds to wait for the --cluster scheduler."
        ),
    ] = 10.0,
    max_memory: MaxMemory = None,
    metric: Annotated[
        str, typer.Option("--metric", help="Metric of the figure and the printed table.")
    ] = "position_rmse",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Output directory (default: out/<scenario name>-sweep). Run again "
            "with the same --out, a sweep skips the cells already finished.",
        ),
    ] = None,
    seed: Seed = None,
    sets: Sets = None,
    no_plots: NoPlots = False,
    quiet: Quiet = False,
    force: Force = False,
) -> None:
    """Run a scenario over a grid of settings; write cells/, runs.csv, summary.csv, figures/.

    Each cell is written as soon as it is finished; a rerun resumes where it stopped.
    """
    from neurotrack.experiments import check_metric, parse_grid, plan_sweep
    from neurotrack.io.experiments import write_sweep

    with _exit_codes():
        check_metric(metric)
    _check_cluster(cluster)
    with _exit_codes(), _warnings_to_stderr():
        plan = plan_sweep(
            scenario,
            parse_grid(grids or []),
            runs_per_cell,
            _overrides(sets or [], seed),
            max_memory=max_memory,
        )
    _require_physics([cell.scenario for cell in plan.cells])
    out_dir = out if out is not None else Path("out") / f"{plan.cells[0].scenario.name}-sweep"
    with _exit_codes():
        claim(out_dir, "sweep", force)
    n_cells = len(plan.cells)
    finished = [0]

    with contextlib.ExitStack() as stack:
        stack.enter_context(_interruptible())
        progress = stack.enter_context(_progress(not quiet))
        task = progress.add_task("preparing", total=None)

        def on_start(todo: int, skipped: int, where: str) -> None:
            finished[0] = skipped
            progress.update(
                task,
                total=todo * runs_per_cell + 1,
                description=f"{todo} of {n_cells} cells to run {where}"
                + (f" ({skipped} already done)" if skipped else ""),
            )

        def on_cell(cell) -> None:
            finished[0] += 1

        try:
            with _exit_codes(out_dir):
                outcome = write_sweep(
                    plan,
                    out_dir,
                    workers=workers,
                    chunk=chunk,
                    cluster=cluster,
                    connect_timeout=connect_timeout,
                    metric=metric,
                    force=force,
                    figures=not no_plots,
                    on_start=on_start,
                    on_cell=on_cell,
                    on_progress=lambda n: progress.advance(task, n),
                    max_memory=max_memory,
                )
        except (_Interrupted, KeyboardInterrupt) as exc:
            code = 143 if isinstance(exc, _Interrupted) else 130
            raise _fail(
                f"interrupted: {finished[0]} of {n_cells} cells are finished and "
                f"kept in {out_dir / 'cells'}; run the same command again to "
                "finish the sweep",
                code,
            ) from None
        progress.advance(task)

    if not quiet:
        result = outcome.result
        mean = result.cell_statistic(metric, "mean").reshape(-1)
        std = result.cell_statistic(metric, "std").reshape(-1)
        p50 = result.cell_statistic(metric, "p50").reshape(-1)
        table = Table(
            title=f"{plan.cells[0].scenario.name}: {metric} "
            f"({METRIC_UNITS[metric]}), {runs_per_cell} runs per cell"
        )
        table.add_column("cell")
        for key in plan.keys:
            table.add_column(key, justify="right")
        for column in ("mean", "std", "p50"):
            table.add_column(column, justify="right")
        for i, cell in enumerate(plan.cells):
            table.add_row(
                Text(cell.id),
                *(Text(value_text(v)) for v in cell.values.values()),
                *(Text(_format_value(json_value(float(a[i])))) for a in (mean, std, p50)),
            )
        _wide_console().print(table)
        typer.echo(
            f"{outcome.computed} cells run, {outcome.skipped} already done "
            f"({outcome.where}); results written to {out_dir}",
            err=True,
        )


@app.command()
def benchmark(
    suite: Annotated[
        str,
        typer.Option(
            "--suite",
            metavar="NAME_OR_PATH",
            help="A shipped suite (default, smoke) or the path of a suite .toml file.",
        ),
    ] = "default",
    controllers: Annotated[
        str | None,
        typer.Option(
            "--controllers",
            help="Comma-separated controllers: labels of the suite or controller kinds "
            "(default: the suite's).",
        ),
    ] = None,
    seeds: Annotated[
        int | None,
        typer.Option(
            "--seeds",
            min=1,
            help="Seeds per cell, the same for every controller (default: the suite's, 64).",
        ),
    ] = None,
    seed_base: Annotated[
        int | None,
        typer.Option("--seed-base", min=0, help="First seed (default: the suite's, 0)."),
    ] = None,
    baseline: Annotated[
        str | None,
        typer.Option(
            "--baseline",
            help="The controller the others are compared with (default: the suite's, bioinspired).",
        ),
    ] = None,
    workers: Workers = None,
    chunk: Chunk = 256,
    cluster: Annotated[
        str | None,
        typer.Option(
            "--cluster",
            metavar="ADDRESS",
            help="Run the tasks on the Dask cluster whose scheduler is at ADDRESS, e.g. "
            "tcp://10.0.0.5:8786 (pip install 'neurotrack\\[cluster]').",
        ),
    ] = None,
    connect_timeout: Annotated[
        float,
        typer.Option(
            "--connect-timeout", min=0.1, help="Seconds to wait for the --cluster scheduler."
        ),
    ] = 10.0,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output directory (default: out/<suite name>-benchmark)."),
    ] = None,
    no_figures: Annotated[
        bool, typer.Option("--no-figures", "--no-plots", help="Do not draw the figures.")
    ] = False,
    quiet: Quiet = False,
    tune_budget: Annotated[
        int | None,
        typer.Option(
            "--tune-budget",
            metavar="N",
            min=1,
            help="First tune every controller with the same budget: N trials each, the "
            "same sampler, seed and tuning seeds, each on its own gains (pip install "
            "'neurotrack\\[tune]'); then benchmark the tuned controllers on the seeds, "
            "which tuning never used. The studies are kept in OUT/tuning: a rerun resumes.",
        ),
    ] = None,
    tune_runs: Annotated[
        int,
        typer.Option(
            "--tune-runs",
            metavar="K",
            min=1,
            help="Tuning seeds per trial, each run in every cell "
            "(seed_base + 2000000 + 0 … K − 1).",
        ),
    ] = 8,
    tune_objective: Annotated[
        str,
        typer.Option("--tune-objective", metavar="METRIC", help="The metric tuning minimises."),
    ] = "position_rmse",
    tune_statistic: Annotated[
        str,
        typer.Option(
            "--tune-statistic", help="Of the metric over cells × tuning seeds: mean or cvar90."
        ),
    ] = "mean",
    tune_seed: Annotated[
        int, typer.Option("--tune-seed", min=0, help="Seed of the sampler, the same for all.")
    ] = 0,
    tune_storage: Annotated[
        str | None,
        typer.Option(
            "--tune-storage",
            metavar="URL",
            help="Optuna storage of the studies (default: sqlite:///OUT/tuning/study.db).",
        ),
    ] = None,
    force: Force = False,
) -> None:
    """Run every controller of a suite in every cell over the same seeds; write
    benchmark.csv, leaderboard.csv, leaderboard.md, benchmark.json, figures/.

    A cell is a trajectory preset under a variant (nominal, noisy, faults, actuated);
    every controller runs the same seeds (common random numbers), and the leaderboard
    gives each key metric's mean with its 95 % t interval and the paired difference to
    the baseline with its 95 % paired t interval. With --tune-budget every controller is
    tuned first, with the same budget, and tuning/ holds the studies and tuned values.
    """
    from neurotrack.experiments.benchmark import (
        PRIMARY_METRIC,
        load_suite,
        plan_benchmark,
        run_benchmark,
    )
    from neurotrack.io.benchmark import write_benchmark

    _check_cluster(cluster)
    with _exit_codes(), _warnings_to_stderr():
        plan = plan_benchmark(
            load_suite(suite),
            _split(controllers),
            seeds=seeds,
            seed_base=seed_base,
            baseline=baseline,
        )
    _require_physics(list(plan.scenarios.values()))
    for note in plan.skipped.values():
        typer.echo(f"note: {note}", err=True)
    if plan.missing_metrics:
        typer.echo(
            f"note: not computed by this version, left out of the leaderboard: "
            f"{', '.join(plan.missing_metrics)}",
            err=True,
        )
    out_dir = out if out is not None else Path("out") / f"{plan.suite.name}-benchmark"
    with _exit_codes():
        claim(out_dir, "benchmark" if tune_budget is None else "tuned benchmark", force)
    if tune_budget is not None:
        from neurotrack.experiments.tuned import TuningBudget

        budget = TuningBudget(tune_budget, tune_runs, tune_objective, tune_statistic, tune_seed)
        plan = _tune_benchmark(plan, budget, out_dir, tune_storage, quiet, no_figures, force)
    try:
        with _interruptible(), _progress(not quiet) as progress, _exit_codes(out_dir):
            task = progress.add_task(
                f"{plan.n_runs} runs (a first run compiles the batch kernel, ~20 s)",
                total=plan.n_runs + 1,
            )
            result = run_benchmark(
                plan,
                workers=workers,
                chunk=chunk,
                cluster=cluster,
                connect_timeout=connect_timeout,
                on_start=lambda name, n: progress.update(task, description=f"{name}: {n} runs"),
                on_progress=lambda n: progress.advance(task, n),
            )
            progress.update(
                task, description="writing results" + ("" if no_figures else " and figures")
            )
            write_benchmark(
                result,
                out_dir,
                figures=not no_figures,
                in_place=tune_budget is not None,
                force=force and tune_budget is None,
            )
            progress.advance(task)
    except (_Interrupted, KeyboardInterrupt) as exc:
        code = 143 if isinstance(exc, _Interrupted) else 130
        kept = (
            f"the tuning is kept in {out_dir / 'tuning'}; the same command skips it"
            if tune_budget is not None
            else f"nothing was written to {out_dir}"
        )
        raise _fail(f"interrupted; {kept}", code) from None

    if not quiet:
        n = int(plan.seeds.size)
        table = Table(
            title=f"suite {plan.suite.name}: mean {PRIMARY_METRIC} "
            f"({METRIC_UNITS[PRIMARY_METRIC]}) and rank, {n} seeds per cell, "
            f"baseline {plan.baseline}"
        )
        table.add_column("cell")
        for name in plan.controllers:
            table.add_column(name, justify="right")
        for cell in plan.cell_names:
            texts = []
            for name in plan.controllers:
                row = result.row(cell, name, PRIMARY_METRIC)
                texts.append(Text(f"{_format_value(json_value(row.stats.mean))} ({row.rank})"))
            table.add_row(Text(cell), *texts)
        _wide_console().print(table)
        diverged = int(result.diverged.sum())
        if diverged:
            typer.echo(
                f"warning: {diverged} of {plan.n_runs} runs diverged; their metrics are "
                "empty in benchmark.csv and counted in the leaderboard",
                err=True,
            )
        times = ", ".join(f"{k} {s:.1f} s" for k, s in result.seconds.items())
        typer.echo(
            f"run times: {times}; total {result.total_seconds:.1f} s ({result.where})", err=True
        )
        typer.echo(f"results written to {out_dir}", err=True)


def _tune_benchmark(
    plan, budget, out_dir: Path, storage: str | None, quiet: bool, no_figures: bool, force: bool
):
    """Tune every controller of a benchmark plan (``benchmark --tune-budget``): the plan
    with the tuned scenarios, after ``OUT/tuning`` is written."""
    from neurotrack.experiments.tune import require_optuna
    from neurotrack.experiments.tuned import describe, plan_tuning, tune_controllers, tuned_plan
    from neurotrack.io.tuned import default_storage, prepare_tuned_dir, write_tuning

    with _exit_codes(), _warnings_to_stderr():
        specs = plan_tuning(plan, budget)
    with _exit_codes(out_dir):
        require_optuna()  # before anything is written
        prepare_tuned_dir(specs, out_dir, force)
    url = storage or default_storage(out_dir)
    where = "the --tune-storage database" if storage else str(out_dir / "tuning" / "study.db")
    total = len(specs) * budget.trials
    try:
        with (
            _interruptible(),
            _progress(not quiet) as progress,
            _exit_codes(out_dir),
            _warnings_to_stderr(),
        ):
            task = progress.add_task(describe(budget, len(plan.cells), len(specs)), total=total)
            done = [0]
            current = [""]

            def on_start(label: str) -> None:
                current[0] = label
                progress.update(task, description=f"tuning {label}")

            def on_trial(study, trial) -> None:
                done[0] += 1
                values = [t.value for t in study.get_trials(deepcopy=False) if t.value is not None]
                best = (
                    f"best {budget.objective} {min(values):.4g}" if values else "no complete trial"
                )
                progress.update(
                    task,
                    completed=min(done[0], total),
                    description=f"tuning {current[0]}: {best}",
                )

            tuned = tune_controllers(specs, url, on_start=on_start, on_trial=on_trial)
            result = tuned_plan(plan, budget, tuned)
            write_tuning(result.tuning, tuned, out_dir, figures=not no_figures)
    except (_Interrupted, KeyboardInterrupt) as exc:
        code = 143 if isinstance(exc, _Interrupted) else 130
        raise _fail(
            f"interrupted while tuning; the finished trials are kept in {where}; run the "
            "same command again to resume",
            code,
        ) from None
    if not quiet:
        for label, t in tuned.items():
            values = ", ".join(f"{k} = {_format_value(v)}" for k, v in t.values.items())
            typer.echo(
                f"tuned {label}: trial {t.number}, {budget.statistic} {budget.objective} "
                f"{t.value:.4g} on the tuning seeds: {values}",
                err=True,
            )
    return result


def _merge_params(table: Sequence[str], given: Sequence[str]) -> list[str]:
    """The scenario's [tune] ranges with the command line's: a --param replaces the
    range of its key and adds the others."""
    from neurotrack.experiments.tune import parse_param

    ranges = {parse_param(text).key: text for text in table}
    for text in given:
        ranges[parse_param(text).key] = text
    return list(ranges.values())


def _interval_text(figures) -> str:
    i = figures.interval
    return f"{_format_value(json_value(i.mean))} [{_format_value(json_value(i.low))}, " + (
        f"{_format_value(json_value(i.high))}]"
    )


@app.command()
def tune(
    scenario: ScenarioArg,
    params: Annotated[
        list[str] | None,
        typer.Option(
            "--param",
            metavar="KEY=LO:HI[:log][:int]",
            help="A setting to tune and its range, e.g. --param controller.c1=0.1:20:log "
            "(repeatable; :log draws in log scale, :int whole numbers). Adds to, or "
            "replaces by key, the params of the scenario's [tune] table.",
        ),
    ] = None,
    objectives: Annotated[
        list[str] | None,
        typer.Option(
            "--objective",
            metavar="METRIC",
            help="A metric to minimise (repeatable; two or more give a Pareto front). "
            "Default: the objectives of the scenario's [tune] table.",
        ),
    ] = None,
    trials: Annotated[
        int,
        typer.Option(
            "--trials",
            min=1,
            help="Finished trials the study should hold; a rerun with more continues it.",
        ),
    ] = 50,
    runs_per_trial: Annotated[
        int,
        typer.Option(
            "--runs-per-trial",
            min=1,
            help="K: every trial runs the same seeds sim.seed + 0 … K − 1 (common random numbers).",
        ),
    ] = 16,
    constraints: Annotated[
        list[str] | None,
        typer.Option(
            "--constraint",
            metavar="METRIC<=BOUND",
            help="A bound on a metric's statistic, e.g. --constraint peak_torque<=15 "
            "(repeatable; >= too). Default: the scenario's [tune] constraints.",
        ),
    ] = None,
    statistic: Annotated[
        str,
        typer.Option(
            "--statistic",
            help="Of each metric over the K seeds: mean, or cvar90 (the mean of the worst 10 %).",
        ),
    ] = "mean",
    sampler: Annotated[
        str | None,
        typer.Option(
            "--sampler",
            help="tpe, cmaes, gp or nsga2 (default: tpe, or nsga2 for two objectives or more).",
        ),
    ] = None,
    sampler_seed: Annotated[
        int,
        typer.Option(
            "--seed",
            min=0,
            help="Seed of the sampler: the same command gives the same study (in one "
            "process). The run seeds come from sim.seed (--set sim.seed=N).",
        ),
    ] = 0,
    heldout: Annotated[
        int,
        typer.Option(
            "--heldout",
            min=2,
            help="Held-out seeds sim.seed + 1000000 + 0 … N − 1 the best point is re-run on.",
        ),
    ] = 64,
    storage: Annotated[
        str | None,
        typer.Option(
            "--storage",
            metavar="URL",
            help="Optuna storage of the study (default: sqlite:///OUT/study.db). A server "
            "database, e.g. postgresql://user@host/db, lets several machines run the "
            "same command on one study.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Output directory (default: out/<scenario name>-tune). Run again with "
            "the same --out, the study resumes.",
        ),
    ] = None,
    sets: Sets = None,
    no_figures: Annotated[
        bool, typer.Option("--no-figures", "--no-plots", help="Do not draw the figures.")
    ] = False,
    quiet: Quiet = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print only the summary, as JSON.")
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Start over: remove what is at --out first (a tune directory of another "
            "study, or of this one, included; a --storage database is not touched).",
        ),
    ] = False,
) -> None:
    """Tune a scenario's settings with Optuna over common seeds; validate the best on
    held-out seeds; write study.db, trials.csv, summary.json, best.toml, figures/.

    Exit 1 when no trial met the constraints or every trial failed (trials.csv and
    summary.json are written then, best.toml is not).
    """
    from neurotrack.experiments.tune import (
        InfeasibleError,
        finished,
        plan_tune,
        require_optuna,
        run_study,
        validate,
    )
    from neurotrack.io.tune import default_storage, prepare_tune_dir, summary_text, write_tune

    loaded = _load(scenario, sets or [], None)
    with _exit_codes(), _warnings_to_stderr():
        spec = plan_tune(
            loaded,
            _merge_params(loaded.tune.params, params or []),
            objectives or loaded.tune.objectives,
            constraints if constraints else loaded.tune.constraints,
            statistic=statistic,
            trials=trials,
            runs_per_trial=runs_per_trial,
            sampler=sampler,
            sampler_seed=sampler_seed,
            heldout=heldout,
        )
    _require_physics([loaded])
    out_dir = out if out is not None else Path("out") / f"{loaded.name}-tune"
    with _exit_codes(out_dir):
        require_optuna()  # before anything is written
        prepare_tune_dir(spec, out_dir, force)
    url = storage or default_storage(out_dir)
    # A server URL may hold a password: it is not echoed.
    where = "the --storage database" if storage else str(Path(out_dir) / "study.db")
    first = spec.objectives[0]
    try:
        with _interruptible(), _progress(not (quiet or as_json)) as progress, _exit_codes(out_dir):
            task = progress.add_task(
                f"{spec.trials} trials of {spec.runs_per_trial} runs (a first run compiles, ~20 s)",
                total=spec.trials + 1,
            )

            def on_trial(study, trial) -> None:
                trials = study.get_trials(deepcopy=False)
                done = finished(trials)
                if len(spec.objectives) == 1:
                    values = [t.value for t in trials if t.value is not None]
                    best = f"best {first} {min(values):.4g}" if values else "no complete trial"
                else:
                    best = f"{len(study.best_trials)} Pareto points"
                progress.update(
                    task, completed=done, description=f"trial {done}/{spec.trials}: {best}"
                )

            study = run_study(spec, url, on_trial=on_trial)
            progress.update(task, description="validating on the held-out seeds")
            result = validate(spec, study)
            write_tune(result, out_dir, figures=not no_figures)
            progress.update(task, completed=spec.trials + 1)
    except (_Interrupted, KeyboardInterrupt) as exc:
        code = 143 if isinstance(exc, _Interrupted) else 130
        raise _fail(
            f"interrupted; the finished trials are kept in {where}; run the same command "
            "again to resume",
            code,
        ) from None
    if not result.best:
        with _exit_codes():
            raise InfeasibleError(
                f"{result.message}; trials.csv and summary.json written to {out_dir}"
            )
    if as_json:
        typer.echo(summary_text(result, indent=None), nl=False)
        return
    if quiet:
        return
    for point in result.best:
        values = ", ".join(f"{k} = {_format_value(v)}" for k, v in point.params.items())
        table = Table(title=f"{loaded.name}: trial {point.number}: {values}")
        for column in (
            "metric",
            f"tuning {spec.statistic}",
            "tuning mean [95 %]",
            f"held-out {spec.statistic}",
            "held-out mean [95 %]",
            "unit",
        ):
            table.add_column(column, justify="left" if column in ("metric", "unit") else "right")
        for metric in spec.metrics:
            tuning, held = point.tuning[metric], point.heldout[metric]
            table.add_row(
                Text(metric),
                Text(_format_value(json_value(tuning.statistic))),
                Text(_interval_text(tuning)),
                Text(_format_value(json_value(held.statistic))),
                Text(_interval_text(held)),
                Text(METRIC_UNITS[metric]),
            )
        _wide_console().print(table)
    typer.echo(
        f"{spec.runs_per_trial} tuning seeds, {spec.heldout_seeds.size} held-out seeds; "
        f"study {spec.study_name} in {where}; results written to {out_dir}",
        err=True,
    )


def main() -> None:
    """Entry point of the ``neurotrack`` console script."""
    app()


if __name__ == "__main__":
    main()
