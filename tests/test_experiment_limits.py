"""Limits and refusals of Monte Carlo runs and sweeps (issue 13, items 4 to 6): requests too
large for the memory, grid values compared by the value the cells run with, damaged sweep
files, and cluster addresses that are not addresses.  Every refusal is one line, exit 2,
before anything runs or is written."""

from __future__ import annotations

import gc
import json
import re
import shutil
import tempfile
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from neurotrack import load_scenario, simulate
from neurotrack.cli import app
from neurotrack.experiments import SweepError, parse_grid, plan_sweep, run_montecarlo
from neurotrack.experiments import executor as ex
from neurotrack.experiments.montecarlo import default_keep_every, montecarlo_memory
from neurotrack.experiments.sweep import run_sweep
from neurotrack.io.experiments import write_montecarlo, write_sweep
from neurotrack.layout import N_METRICS
from neurotrack.scenario import ScenarioError

runner = CliRunner()

SHORT = ["--set", "sim.duration=0.5"]
SHORT_SET = {"sim.duration": 0.5}
MC_ARGS = ["montecarlo", "report", *SHORT, "--no-plots", "--quiet"]
SWEEP_ARGS = ["sweep", "report", *SHORT, "--runs-per-cell", "3", "--no-plots", "--quiet"]


def one_line_error(result) -> str:
    """The refusal's message, after checking it is exactly one ``error:`` line."""
    text = result.stderr
    assert "Traceback" not in text + result.stdout and "Exception ignored" not in text
    assert text.startswith("error: ") and text.count("\n") == 1, text
    return text


@pytest.fixture
def nothing_runs(monkeypatch):
    """Fail the test if any task is run (the refusal must come first)."""

    def refuse(self, tasks, keep_every):
        raise AssertionError("a task was run")

    monkeypatch.setattr(ex.Runner, "run", refuse)


# ---------------------------------------------------------------- memory


def test_a_robot_is_estimated_at_its_full_log():
    assert (
        ex.robot_bytes(6) == simulate(load_scenario("report", {"sim.duration": 0.06})).data.nbytes
    )


def test_machine_memory_is_known_here_and_is_the_default_limit():
    memory = ex.machine_memory()
    assert memory is not None and memory > 2**28
    with pytest.raises(SweepError) as info:
        ex.check_memory(int(memory), "the test request", "ask for less")
    message = str(info.value)
    assert ex.size_text(memory) in message and "75%" in message and "--max-memory" in message
    ex.check_memory(int(ex.MEMORY_FRACTION * memory) - 1, "the test request", "ask for less")


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_max_memory_must_be_a_positive_number(bad):
    with pytest.raises(SweepError, match="--max-memory"):
        ex.check_memory(1, "a request", "ask for less", bad)


@pytest.mark.parametrize(
    "args",
    [
        ["montecarlo", "report", "--runs", "1000000000"],
        ["sweep", "report", "--grid", "controller.c1=1,2", "--runs-per-cell", "1000000000"],
    ],
    ids=["montecarlo", "sweep"],
)
def test_a_billion_runs_are_refused_with_the_figure_before_anything_runs(
    args, tmp_path, monkeypatch, nothing_runs
):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    message = one_line_error(result)
    # The figure (more than a terabyte at > 1 kB a run), the limit and the option.
    assert " GB of memory, more than " in message and "75% of this machine's" in message
    figure = float(message.split("needs about ")[1].split(" GB")[0].replace(",", ""))
    assert figure > 1000
    assert "--max-memory GB" in message
    assert list(tmp_path.iterdir()) == []


def _mc_estimate(n_runs: int) -> int:
    scenario = load_scenario("report", {"sim.duration": 0.5})
    keep = default_keep_every(scenario.n_steps)
    robots = ex.concurrent_robots(None, None, n_runs, ex.DEFAULT_CHUNK)
    return montecarlo_memory(n_runs, scenario.n_steps, keep, robots)


def test_montecarlo_just_inside_the_limit_runs_and_just_beyond_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    limit = str((_mc_estimate(20) + 1) / 1e9)  # GB, one byte above the estimate of 20 runs
    beyond = runner.invoke(
        app, [*MC_ARGS, "--runs", "21", "--max-memory", limit, "--out", str(tmp_path / "a")]
    )
    assert beyond.exit_code == 2
    message = one_line_error(beyond)
    assert "the Monte Carlo of 21 runs needs about" in message
    assert "(the limit of --max-memory)" in message
    assert not (tmp_path / "a").exists()
    inside = runner.invoke(
        app, [*MC_ARGS, "--runs", "20", "--max-memory", limit, "--out", str(tmp_path / "b")]
    )
    assert inside.exit_code == 0, inside.output
    assert (tmp_path / "b" / "runs.csv").read_text().count("\n") == 1 + 20


def test_sweep_just_inside_the_limit_runs_and_just_beyond_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    grid = ["--grid", "controller.c1=1,2"]
    plan = plan_sweep("report", parse_grid(grid[1:]), 3, {"sim.duration": 0.5})
    limit = str((plan.memory() + 1) / 1e9)
    beyond = runner.invoke(
        app,
        [
            *SWEEP_ARGS,
            *grid,
            "--runs-per-cell",
            "4",
            "--max-memory",
            limit,
            "--out",
            str(tmp_path / "a"),
        ],
    )
    assert beyond.exit_code == 2
    assert "the sweep of 2 cells × 4 runs per cell needs about" in one_line_error(beyond)
    assert not (tmp_path / "a").exists()
    inside = runner.invoke(
        app, [*SWEEP_ARGS, *grid, "--max-memory", limit, "--out", str(tmp_path / "b")]
    )
    assert inside.exit_code == 0, inside.output
    assert sorted(p.name for p in (tmp_path / "b" / "cells").iterdir()) == [
        "cell-000.csv",
        "cell-001.csv",
    ]


def test_sweep_plan_refuses_before_making_the_cells(monkeypatch):
    # The cells' seeds alone would be 8 GB; the plan refuses before any cell is validated.
    def no_cells(*args, **kwargs):
        raise AssertionError("a cell was made")

    monkeypatch.setattr("neurotrack.experiments.sweep.load_scenario", no_cells)
    with pytest.raises(SweepError, match="1,000,000,000 runs per cell"):
        plan_sweep("report", {"controller.c1": (1.0,)}, 10**9)


# Traced but not the request's: a task's noise generators and the garbage their typed list
# leaves for the collector (about 10 MB measured).
FIXED_BYTES = 16_000_000


def test_memory_estimates_cover_what_the_requests_allocate():
    """The estimates against tracemalloc's peak of the Python-side allocations of a run and
    its files (the compiled loop's logs, not traced, are left out of both)."""
    scenario = load_scenario("report", SHORT_SET)
    run_montecarlo(scenario, 4)  # compiled and loaded before tracing
    with tempfile.TemporaryDirectory() as tmp:
        tracemalloc.start()
        try:
            mc = run_montecarlo(scenario, 8000)
            write_montecarlo(mc, Path(tmp) / "mc", figures=False)
            del mc
            _, mc_peak = tracemalloc.get_traced_memory()
            gc.collect()
            tracemalloc.reset_peak()
            before, _ = tracemalloc.get_traced_memory()
            plan = plan_sweep("report", {"controller.c1": (1.0, 2.0, 3.0)}, 3000, SHORT_SET)
            write_sweep(plan, Path(tmp) / "sweep", figures=False)
            sweep_peak = tracemalloc.get_traced_memory()[1] - before
        finally:
            tracemalloc.stop()
    mc_estimate = montecarlo_memory(8000, scenario.n_steps, default_keep_every(scenario.n_steps), 0)
    sweep_estimate = plan.memory(cluster=True)  # no robots: their logs are not traced
    assert mc_peak <= mc_estimate + FIXED_BYTES and mc_estimate <= 3 * mc_peak
    assert sweep_peak <= sweep_estimate + FIXED_BYTES and sweep_estimate <= 3 * sweep_peak
    print(f"{mc_peak=:,} {mc_estimate=:,} {sweep_peak=:,} {sweep_estimate=:,}")


# ---------------------------------------------------------------- grid spellings


def test_grid_values_spelled_otherwise_resume_and_other_values_are_named(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "s"
    first = runner.invoke(app, [*SWEEP_ARGS, "--grid", "controller.c1=1,2", "--out", str(out)])
    assert first.exit_code == 0, first.output
    files = sorted(p for p in out.rglob("*") if p.is_file())
    stamps = {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in files}
    tables = {p: p.read_bytes() for p in files}
    again = runner.invoke(
        app, [*SWEEP_ARGS, "--grid", "controller.c1=1.0,2.0", "--out", str(out), "--quiet"]
    )
    assert again.exit_code == 0, again.output
    # Nothing recomputed (no cell file rewritten) and the same tables, byte for byte.
    for p in out.glob("cells/*.csv"):
        assert (p.stat().st_ino, p.stat().st_mtime_ns) == stamps[p]
    assert {p: p.read_bytes() for p in files} == tables
    other = runner.invoke(app, [*SWEEP_ARGS, "--grid", "controller.c1=1,3", "--out", str(out)])
    assert other.exit_code == 2
    message = one_line_error(other)
    assert "--grid controller.c1: 1.0, 2.0 in it, 1.0, 3.0 asked" in message
    assert {p: p.read_bytes() for p in files} == tables


@given(
    n=st.integers(1, 60),
    spelling=st.sampled_from(["{n}", "{n}.0", "{n}e0", "+{n}", "{n}0e-1", "{n}.000"]),
)
@settings(max_examples=12)
def test_every_spelling_of_a_number_plans_the_same_sweep(n, spelling):
    text = spelling.format(n=n)
    given_plan = plan_sweep("report", parse_grid([f"controller.c1={text},99"]), 2, SHORT_SET)
    plain = plan_sweep("report", {"controller.c1": (float(n), 99.0)}, 2, SHORT_SET)
    assert json.dumps(given_plan.manifest()) == json.dumps(plain.manifest())
    assert given_plan.cells[0].texts == [repr(float(n))]


def test_two_spellings_of_one_setting_are_refused():
    # parse_grid refuses 1,1e0 on the command line; plan_sweep, given values, too.
    with pytest.raises(ScenarioError, match=r"--grid controller.c1: 1 and 1\.0 are the same"):
        plan_sweep("report", {"controller.c1": (1, 1.0)}, 2, SHORT_SET)
    with pytest.raises(ScenarioError, match="given twice"):
        parse_grid(["controller.c1=1,1e0"])


def test_other_scenario_settings_and_seeds_are_named(tmp_path):
    plan = plan_sweep("report", {"controller.c1": (1.0, 2.0)}, 2, SHORT_SET)
    run_sweep(plan, tmp_path / "s")
    changed = plan_sweep(
        "report", {"controller.c1": (1.0, 2.0)}, 2, {**SHORT_SET, "robot.mass": 12}
    )
    with pytest.raises(SweepError, match=r"robot\.mass: 10\.0 in it, 12\.0 asked"):
        run_sweep(changed, tmp_path / "s")
    seeded = plan_sweep("report", {"controller.c1": (1.0, 2.0)}, 2, {**SHORT_SET, "sim.seed": 7})
    with pytest.raises(SweepError, match=r"first seed \(sim\.seed\): 0 in it, 7 asked"):
        run_sweep(seeded, tmp_path / "s")
    more = plan_sweep("report", {"controller.c1": (1.0, 2.0)}, 3, SHORT_SET)
    with pytest.raises(SweepError, match="--runs-per-cell: 2 in it, 3 asked"):
        run_sweep(more, tmp_path / "s")
    wider = plan_sweep("report", {"controller.c1": (1.0, 2.0, 4.0)}, 2, SHORT_SET)
    with pytest.raises(
        SweepError, match=r"controller\.c1: 1\.0, 2\.0 in it, 1\.0, 2\.0, 4\.0 asked"
    ):
        run_sweep(wider, tmp_path / "s")
    keys = plan_sweep(
        "report", {"controller.c1": (1.0, 2.0), "controller.c2": (5.0,)}, 2, SHORT_SET
    )
    with pytest.raises(
        SweepError, match="grid's keys: controller.c1 in it, controller.c1, controller.c2"
    ):
        run_sweep(keys, tmp_path / "s")


def test_cell_files_of_the_old_spelling_resume_and_tables_agree(tmp_path):
    """A directory written when tables kept the grid's spelling (``1`` for 1.0) resumes
    without recomputing, and its runs.csv is that of a sweep written now."""
    plan = plan_sweep("report", {"controller.c1": (1.0, 2.0)}, 3, SHORT_SET)
    run_sweep(plan, tmp_path / "now")
    old = tmp_path / "old"
    shutil.copytree(tmp_path / "now", old)
    for cell in (old / "cells").glob("*.csv"):
        text = cell.read_text()
        cell.write_text(text.replace(",1.0,", ",1,").replace(",2.0,", ",2,"))
        assert cell.read_text() != text
    outcome = run_sweep(plan, old)
    assert (outcome.computed, outcome.skipped) == (0, 2)
    assert (old / "runs.csv").read_bytes() == (tmp_path / "now" / "runs.csv").read_bytes()


# ---------------------------------------------------------------- damaged sweep files


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished two-cell sweep of :data:`SHORT_PLAN`."""
    out = tmp_path_factory.mktemp("finished") / "s"
    run_sweep(_short_plan(), out)
    return out


def _short_plan():
    return plan_sweep("report", {"controller.c1": (1.0, 2.0)}, 3, SHORT_SET)


def _replace_line(text: str, line: int, old: str, new: str) -> str:
    lines = text.split("\n")
    assert old in lines[line]
    lines[line] = lines[line].replace(old, new, 1)
    return "\n".join(lines)


def _damage_metric(text: str) -> bytes:
    lines = text.split("\n")
    lines[1] = re.sub(r",False,[^,]*,", ",False,fast,", lines[1], count=1)
    assert lines[1] != text.split("\n")[1]
    return "\n".join(lines).encode()


CELL_DAMAGE = {
    "non-numeric metric": (_damage_metric, "a metric is not a number"),
    "non-numeric seed": (
        lambda t: _replace_line(t, 2, ",1,False,", ",one,False,").encode(),
        "a seed is not an integer",
    ),
    "missing column in a row": (
        lambda t: _replace_line(
            t, 2, t.split("\n")[2], t.split("\n")[2].rsplit(",", 1)[0]
        ).encode(),
        # cell, the one key, seed, diverged, then the metrics
        f"line 3 has {N_METRICS + 3} columns, not {N_METRICS + 4}",
    ),
    "missing column in the header": (
        lambda t: _replace_line(t, 0, ",seed,", ",").encode(),
        "its columns differ",
    ),
    "invalid UTF-8": (lambda t: t.encode() + b"\xff\xfe\n", "not UTF-8"),
    "empty": (lambda t: b"", "its columns differ"),
    "rows missing": (lambda t: "\n".join(t.split("\n")[:2]).encode(), "it has 1 rows, not 3"),
    "diverged not a flag": (
        lambda t: _replace_line(t, 1, ",False,", ",maybe,").encode(),
        "diverged is 'maybe'",
    ),
    "another cell's rows": (
        lambda t: t.replace("cell-001,", "cell-000,").encode(),
        "is of 'cell-000'",
    ),
    "other grid values": (
        lambda t: t.replace(",2.0,", ",5.0,").encode(),
        "grid values differ",
    ),
}

MANIFEST_DAMAGE = {
    "not JSON": (lambda t: t[: len(t) // 2].encode(), "not JSON"),
    "invalid UTF-8": (lambda t: b"\xff" + t.encode(), "not UTF-8"),
    "a list": (lambda t: b"[1, 2]", "a JSON list, not an object"),
    "a number": (lambda t: b"3", "a JSON int, not an object"),
    "cells missing": (
        lambda t: json.dumps({k: v for k, v in json.loads(t).items() if k != "cells"}).encode(),
        "its cells are not",
    ),
    "runs not a number": (
        lambda t: json.dumps({**json.loads(t), "runs_per_cell": "3"}).encode(),
        "runs_per_cell is not an integer",
    ),
    "grid not a table": (
        lambda t: json.dumps({**json.loads(t), "grid": [1.0, 2.0]}).encode(),
        "grid is not a table",
    ),
    "another format": (
        lambda t: json.dumps({**json.loads(t), "neurotrack_sweep": 99}).encode(),
        "not a sweep manifest of format 1",
    ),
}


@pytest.mark.parametrize("case", list(CELL_DAMAGE))
def test_damaged_cell_file_is_named_before_anything_runs(case, finished, tmp_path, monkeypatch):
    damage, words = CELL_DAMAGE[case]
    out = tmp_path / "s"
    shutil.copytree(finished, out)
    cell = out / "cells" / "cell-001.csv"
    cell.write_bytes(damage(cell.read_text()))
    (out / "cells" / "cell-000.csv").unlink()  # a cell left to run: it must not run
    monkeypatch.chdir(tmp_path)
    with monkeypatch.context() as m:
        m.setattr(ex.Runner, "run", lambda *a: (_ for _ in ()).throw(AssertionError("ran")))
        result = runner.invoke(app, [*SWEEP_ARGS, "--grid", "controller.c1=1,2", "--out", str(out)])
    assert result.exit_code == 2
    message = one_line_error(result)
    assert f"{cell}: " in message and words in message
    assert "remove the file to recompute the cell" in message
    assert not (out / "cells" / "cell-000.csv").exists()
    # Removing the file it names is enough: the sweep finishes and is the undamaged one.
    cell.unlink()
    outcome = run_sweep(_short_plan(), out)
    assert outcome.computed == 2
    assert (out / "runs.csv").read_bytes() == (finished / "runs.csv").read_bytes()


@pytest.mark.parametrize("case", list(MANIFEST_DAMAGE))
def test_damaged_manifest_is_named(case, finished, tmp_path, monkeypatch, nothing_runs):
    damage, words = MANIFEST_DAMAGE[case]
    out = tmp_path / "s"
    shutil.copytree(finished, out)
    manifest = out / "sweep.json"
    manifest.write_bytes(damage(manifest.read_text()))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, [*SWEEP_ARGS, "--grid", "controller.c1=1,2", "--out", str(out)])
    assert result.exit_code == 2
    message = one_line_error(result)
    assert f"{manifest} is damaged (" in message and words in message
    assert f"remove the directory {out}" in message
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


@given(data=st.data())
@settings(max_examples=30)
def test_any_damage_to_a_cell_file_is_read_or_refused_by_name(finished, data):
    """Bytes deleted, inserted or replaced anywhere in a cell file: the sweep either reads
    it (a digit of a metric changed is still a number) or refuses naming the file."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "s"
        shutil.copytree(finished, out)
        cell = out / "cells" / "cell-000.csv"
        raw = bytearray(cell.read_bytes())
        at = data.draw(st.integers(0, len(raw) - 1))
        length = data.draw(st.integers(1, 8))
        insert = data.draw(st.binary(min_size=0, max_size=8))
        raw[at : at + length] = insert
        cell.write_bytes(bytes(raw))
        try:
            run_sweep(_short_plan(), out)
        except SweepError as exc:
            assert str(cell) in str(exc) and "remove the file" in str(exc)


# ---------------------------------------------------------------- cluster addresses

MALFORMED = {
    "nonsense": "no port number",
    "tcp://256.1.1.1:1": "256.1.1.1 is not an IPv4 address",
    "http://x": "unknown scheme 'http'",
    "tcp://scheduler": "no port number",
    "tcp://scheduler:0": "port 0 is not in 1 … 65535",
    "tcp://scheduler:65536": "port 65536",
    "tcp://scheduler:87a6": "no port number",
    "tcp://:8786": "'' is not a host name",
    "tcp://-host:8786": "'-host' is not a host name",
    "tcp://a b:8786": "'a b' is not a host name",
    "tcp://[::g]:8786": "[::g] is not an IPv6 address",
    "tcp://1.2.3:8786": "1.2.3 is not an IPv4 address",
    "ucx://10.0.0.5:8786": "unknown scheme 'ucx'",
}
WELL_FORMED = [
    "tcp://10.0.0.5:8786",
    "tls://scheduler.example.org:8786",
    "ws://dask_scheduler:80",
    "wss://scheduler:443",
    "127.0.0.1:8786",
    "tcp://[::1]:8786",
    "tcp://localhost:1",
    "inproc://10.0.0.5/1234/1",
]


@pytest.mark.parametrize("address", list(MALFORMED))
def test_malformed_address_is_refused_naming_what_is_wrong(address):
    with pytest.raises(SweepError) as info:
        ex.check_address(address)
    assert f"--cluster {address}: " in str(info.value) and MALFORMED[address] in str(info.value)


@pytest.mark.parametrize("address", WELL_FORMED)
def test_well_formed_address_passes(address):
    ex.check_address(address)


@given(host=st.ip_addresses(v=4), port=st.integers(-5, 70000))
def test_ipv4_addresses_pass_exactly_with_a_port_in_range(host, port):
    address = f"tcp://{host}:{port}"
    if 1 <= port <= 65535:
        ex.check_address(address)
    else:
        with pytest.raises(SweepError, match="port"):
            ex.check_address(address)


COMMANDS = {
    "sweep": [*SWEEP_ARGS, "--grid", "controller.c1=1,2"],
    "benchmark": ["benchmark", "--suite", "smoke", "--no-figures", "--quiet"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("address", ["nonsense", "tcp://256.1.1.1:1", "http://x"])
def test_cli_refuses_a_malformed_address_without_dask(
    command, address, tmp_path, monkeypatch, capfd
):
    dask_distributed = pytest.importorskip("dask.distributed")

    def no_client(*args, **kwargs):
        raise AssertionError("a Dask client was made")

    monkeypatch.setattr(dask_distributed, "Client", no_client)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    result = runner.invoke(app, [*COMMANDS[command], "--cluster", address, "--out", str(out)])
    gc.collect()  # a half-made client would print its destructor's exception now
    assert result.exit_code == 2
    message = one_line_error(result)
    assert f"--cluster {address}: " in message
    assert "Exception ignored" not in capfd.readouterr().err
    assert not out.exists()
