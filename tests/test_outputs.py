"""Output paths: a command replaces only its own kind of output, an empty directory or a
new path (``--force`` replaces anything else); paths that can never be an output are
refused; an interrupt leaves nothing behind and the previous output intact; directories
follow the umask; concurrent writers leave no temporaries."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from neurotrack import outputs
from neurotrack.atomic import atomic_directory, publish_new_directory
from neurotrack.cli import app
from neurotrack.outputs import (
    KINDS,
    MANIFEST,
    OutputError,
    check_path,
    claim,
    kind_of,
    manifest_text,
    prepare_in_place,
)

runner = CliRunner()

SHORT = ["--set", "sim.duration=1.0"]

SMOKE_SUITE = """
trajectories = ["line"]
variants = ["nominal"]
controllers = ["bioinspired", "conventional"]
seeds = 2
[overrides]
"sim.duration" = 1.0
"""

# Each writing command, with the arguments that make it quick; "{out}" is --out.
COMMANDS = {
    "run": ["run", "report", *SHORT, "--no-plots", "--quiet", "--out", "{out}"],
    "comparison": [
        "compare",
        "report",
        *SHORT,
        "--controllers",
        "bioinspired,conventional",
        "--no-plots",
        "--quiet",
        "--out",
        "{out}",
    ],
    "montecarlo": [
        "montecarlo",
        "report",
        *SHORT,
        "--runs",
        "2",
        "--no-plots",
        "--quiet",
        "--out",
        "{out}",
    ],
    "sweep": [
        "sweep",
        "report",
        *SHORT,
        "--grid",
        "controller.c1=1,2",
        "--runs-per-cell",
        "1",
        "--no-plots",
        "--quiet",
        "--out",
        "{out}",
    ],
    "benchmark": ["benchmark", "--suite", "{suite}", "--no-figures", "--quiet", "--out", "{out}"],
}


def _args(kind: str, out: Path, suite: Path) -> list[str]:
    return [a.format(out=out, suite=suite) for a in COMMANDS[kind]]


def _snapshot(path: Path) -> dict[str, str]:
    """Every file under ``path`` (or ``path`` itself) with its digest and mode."""
    if path.is_file():
        return {".": hashlib.sha256(path.read_bytes()).hexdigest()}
    return {
        p.relative_to(path).as_posix(): (
            hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        )
        + f":{p.stat().st_mode:o}"
        for p in sorted(path.rglob("*"))
    }


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture
def suite(tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text(SMOKE_SUITE, encoding="utf-8")
    return path


def _user_dir(tmp_path: Path) -> Path:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "my.toml").write_text('name = "mine"\n', encoding="utf-8")
    (mine / "notes.txt").write_text("notes\n", encoding="utf-8")
    return mine


def _other_kind(tmp_path: Path, kind: str) -> Path:
    other = tmp_path / "other"
    other.mkdir()
    (other / MANIFEST).write_text(manifest_text(kind), encoding="utf-8")
    (other / "keep.csv").write_text("1\n", encoding="utf-8")
    return other


@pytest.mark.parametrize("kind", sorted(COMMANDS))
def test_each_command_refuses_what_is_not_its_own_and_force_replaces_it(tmp_path, suite, kind):
    precious = tmp_path / "precious.txt"
    precious.write_text("do not lose me\n", encoding="utf-8")
    foreign = "run" if kind != "run" else "montecarlo"
    targets = [_user_dir(tmp_path), precious, _other_kind(tmp_path, foreign)]
    for target in targets:
        before = _snapshot(target)
        result = runner.invoke(app, _args(kind, target, suite))
        assert result.exit_code == 2, (kind, target, result.output)
        assert "--force" in result.output and "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) == 1, result.output
        assert _snapshot(target) == before
    for target in targets:
        result = runner.invoke(app, [*_args(kind, target, suite), "--force"])
        assert result.exit_code == 0, (kind, target, result.output)
        assert target.is_dir() and kind_of(target) == kind
    assert _hidden(tmp_path) == []


@pytest.mark.parametrize("kind", sorted(COMMANDS))
def test_each_command_replaces_its_own_output_and_an_empty_directory(tmp_path, suite, kind):
    out = tmp_path / "out"
    out.mkdir()
    assert runner.invoke(app, _args(kind, out, suite)).exit_code == 0
    assert kind_of(out) == kind
    again = runner.invoke(app, _args(kind, out, suite))
    assert again.exit_code == 0, again.output
    assert _hidden(tmp_path) == []


@pytest.mark.parametrize("path", ["", ".", "..", "/", "a/.."])
def test_paths_that_cannot_be_an_output_are_refused_even_with_force(tmp_path, path):
    before = sorted(os.listdir(tmp_path))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        result = runner.invoke(app, ["run", "report", *SHORT, "--out", path, "--force"])
    finally:
        os.chdir(cwd)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize("kind", sorted(COMMANDS))
def test_each_command_refuses_an_out_below_a_file(tmp_path, suite, kind):
    afile = tmp_path / "afile"
    afile.write_text("mine\n", encoding="utf-8")
    for out in (afile / "x", afile / "x" / "y"):
        for force in ([], ["--force"]):
            result = runner.invoke(app, [*_args(kind, out, suite), *force])
            assert result.exit_code == 2, (kind, out, result.output)
            assert f"{afile} is a file" in result.output and "Traceback" not in result.output
    assert afile.read_text(encoding="utf-8") == "mine\n"
    assert sorted(os.listdir(tmp_path)) == ["afile", "suite.toml"]


def test_the_working_directory_and_its_parents_are_refused(tmp_path, monkeypatch):
    inner = tmp_path / "a" / "b"
    inner.mkdir(parents=True)
    monkeypatch.chdir(inner)
    for path in (inner, tmp_path / "a", tmp_path):
        with pytest.raises(OutputError, match="working directory"):
            check_path(path)
    assert check_path(inner / "new") == inner / "new"


def test_claim_names_what_is_there(tmp_path):
    mine = _user_dir(tmp_path)
    with pytest.raises(OutputError, match=r"not a run .* 2 entries \(my.toml, notes.txt\)"):
        claim(mine, "run")
    with pytest.raises(OutputError, match="is a sweep"):
        claim(_other_kind(tmp_path, "sweep"), "montecarlo")
    # A sweep written before the marks existed is known by its own manifest.
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "sweep.json").write_text("{}", encoding="utf-8")
    assert kind_of(legacy) == "sweep"
    assert claim(legacy, "sweep") == legacy
    assert set(KINDS) >= {"run", "comparison", "montecarlo", "sweep", "benchmark", "tune"}


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_output_directories_follow_the_umask(tmp_path, mask):
    out = tmp_path / "out"
    previous = os.umask(mask)
    try:
        result = runner.invoke(app, ["run", "report", *SHORT, "--quiet", "--out", str(out)])
    finally:
        os.umask(previous)
    assert result.exit_code == 0, result.output
    assert out.stat().st_mode & 0o777 == 0o777 & ~mask
    assert (out / "figures").stat().st_mode & 0o777 == 0o777 & ~mask
    assert (out / "metrics.json").stat().st_mode & 0o777 == 0o666 & ~mask


def test_two_writers_at_once_leave_the_last_and_no_temporaries(tmp_path):
    out = tmp_path / "out"
    with atomic_directory(out) as first:
        (first / "first.txt").write_text("1", encoding="utf-8")
        with atomic_directory(out) as second:
            (second / "second.txt").write_text("2", encoding="utf-8")
        assert sorted(os.listdir(out)) == ["second.txt"]
    assert sorted(os.listdir(out)) == ["first.txt"]
    assert os.listdir(tmp_path) == ["out"]


def test_a_new_directory_is_published_only_where_nothing_is(tmp_path):
    def build(text):
        return lambda folder: (folder / "f.txt").write_text(text, encoding="utf-8")

    absent, empty, full, file = (tmp_path / n for n in ("absent", "empty", "full", "file"))
    empty.mkdir()
    full.mkdir()
    (full / "mine.txt").write_text("mine", encoding="utf-8")
    file.write_text("mine", encoding="utf-8")
    assert publish_new_directory(absent, build("a"))
    assert publish_new_directory(empty, build("e"))
    assert (absent / "f.txt").read_text(encoding="utf-8") == "a"
    assert (empty / "f.txt").read_text(encoding="utf-8") == "e"
    assert not publish_new_directory(full, build("x"))
    assert not publish_new_directory(file, build("x"))
    assert os.listdir(full) == ["mine.txt"]
    assert file.read_text(encoding="utf-8") == "mine"
    # The first of two writers at once is refused, not merged or replaced.
    inner = tmp_path / "raced"
    assert not publish_new_directory(inner, lambda _: publish_new_directory(inner, build("2")))
    assert os.listdir(inner) == ["f.txt"]
    assert (inner / "f.txt").read_text(encoding="utf-8") == "2"
    assert sorted(os.listdir(tmp_path)) == ["absent", "empty", "file", "full", "raced"]


def test_a_study_created_by_another_process_meanwhile_is_found(tmp_path, monkeypatch):
    """The race CI met: two ``tune`` processes on one new ``--out``.  The other one's
    directory appears between this one's check and its publish."""
    out = tmp_path / "out"
    identity = {"kind": "neurotrack tune", "study_name": "s"}
    real = outputs.publish_new_directory

    def other_first(target, build):
        monkeypatch.setattr(outputs, "publish_new_directory", real)
        assert prepare_in_place(target, "tune", "tune.json", identity) == (out, None)
        return real(target, build)

    monkeypatch.setattr(outputs, "publish_new_directory", other_first)
    assert prepare_in_place(out, "tune", "tune.json", identity) == (out, identity)
    assert sorted(os.listdir(out)) == [MANIFEST, "tune.json"]
    assert os.listdir(tmp_path) == ["out"]


def test_many_writers_on_one_new_study_all_succeed_and_one_creates_it(tmp_path):
    identity = {"kind": "neurotrack tune", "study_name": "s"}
    for i in range(20):
        out = tmp_path / f"out{i}"
        start = threading.Barrier(6)
        found: list[object] = []

        def writer(out=out, start=start, found=found):
            start.wait()
            try:
                found.append(prepare_in_place(out, "tune", "tune.json", identity)[1])
            except OutputError as exc:
                found.append(exc)

        threads = [threading.Thread(target=writer) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert found.count(None) == 1, found
        assert found.count(identity) == 5, found
    assert len(os.listdir(tmp_path)) == 20


def test_a_failed_write_keeps_the_previous_directory(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old", encoding="utf-8")
    with pytest.raises(RuntimeError), atomic_directory(out) as tmp:
        (tmp / "new.txt").write_text("new", encoding="utf-8")
        raise RuntimeError("disk full")
    assert os.listdir(out) == ["old.txt"]
    assert os.listdir(tmp_path) == ["out"]


def test_animate_refuses_a_directory_and_an_existing_file_unless_forced(tmp_path):
    run_dir = tmp_path / "run"
    assert (
        runner.invoke(app, ["run", "report", *SHORT, "--quiet", "--out", str(run_dir)]).exit_code
        == 0
    )
    folder = tmp_path / "clip.gif"
    folder.mkdir()
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(folder), "--frames", "2"])
    assert result.exit_code == 2 and "is a directory" in result.output
    clip = tmp_path / "clip2.gif"
    clip.write_bytes(b"mine")
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(clip), "--frames", "2"])
    assert result.exit_code == 2 and "--force" in result.output
    assert clip.read_bytes() == b"mine"
    args = ["animate", str(run_dir), "--out", str(clip), "--frames", "2", "--force"]
    forced = runner.invoke(app, args)
    assert forced.exit_code == 0, forced.output
    assert clip.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_plot_keeps_a_figures_directory_that_holds_other_files(tmp_path):
    run_dir = tmp_path / "run"
    args = ["run", "report", *SHORT, "--quiet", "--no-plots", "--out", str(run_dir)]
    assert runner.invoke(app, args).exit_code == 0
    figures = run_dir / "figures"
    figures.mkdir()
    (figures / "my_notes.md").write_text("mine\n", encoding="utf-8")
    result = runner.invoke(app, ["plot", str(run_dir)])
    assert result.exit_code == 2 and "my_notes.md" in result.output
    assert os.listdir(figures) == ["my_notes.md"]
    assert runner.invoke(app, ["plot", str(run_dir), "--force"]).exit_code == 0
    assert all(name.endswith(".png") for name in os.listdir(figures))
    # Figures only: plot replaces them without --force.
    assert runner.invoke(app, ["plot", str(run_dir)]).exit_code == 0


# --- interrupts --------------------------------------------------------------------------

# The child process runs the CLI with one drawing function made slow, writes a flag file
# when it is inside it (the temporary output exists then), and waits to be terminated.
CHILD = """
import sys, time
from pathlib import Path
import neurotrack.{module} as target

flag = Path(sys.argv[1])
real = target.{function}

def slow(*args, **kwargs):
    flag.write_text("inside", encoding="utf-8")
    time.sleep(120)
    return real(*args, **kwargs)

target.{function} = slow
from neurotrack.cli import main
sys.argv = ["neurotrack", *sys.argv[2:]]
main()
"""


def _terminate_inside(tmp_path: Path, module: str, function: str, args: list[str]):
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent(CHILD.format(module=module, function=function)))
    flag = tmp_path / "inside.flag"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(flag), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    deadline = time.monotonic() + 300
    while not flag.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"the child never reached {function}: {err}")
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.parametrize(
    ("command", "module", "function"),
    [
        ("run", "io.runs", "save_figures"),
        ("compare", "io.compare", "save_comparison_figures"),
        ("plot", "plots", "save_figures"),
    ],
)
def test_sigterm_part_way_leaves_no_temporaries_and_the_previous_output(
    tmp_path, command, module, function
):
    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    pick = ["--controllers", "bioinspired,conventional"] if command == "compare" else []
    first = "compare" if command == "compare" else "run"
    made = runner.invoke(app, [first, "report", *SHORT, *pick, "--quiet", "--out", str(out)])
    assert made.exit_code == 0, made.output
    before = _snapshot(out)
    if command == "plot":
        args = ["plot", str(out)]
    else:
        args = [command, "report", *SHORT, *pick, "--set", "sim.seed=9", "--quiet"]
        args += ["--out", str(out)]
    code, err = _terminate_inside(tmp_path, module, function, args)
    assert code == 143, err
    assert "interrupted; nothing was written" in err and "Traceback" not in err
    assert _snapshot(out) == before
    assert _hidden(work) == []
    assert _hidden(out) == []
