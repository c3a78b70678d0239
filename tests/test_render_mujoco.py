"""`neurotrack animate --engine mujoco`: the replayed frames show the robot where the log
puts it and the reference path; the GIF and the MP4 (read back with ffprobe) have the frames
and size asked for; bad input is refused with exit 2 and no file.

MuJoCo binds its OpenGL backend when it is first imported, and another test module may
have imported it in this process already (with MUJOCO_GL unset: GLFW, which needs a
display).  So whatever renders runs in a fresh Python process, started without MUJOCO_GL,
which also checks that the renderer then chooses EGL by itself.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image, ImageSequence
from typer.testing import CliRunner

from neurotrack import load_run
from neurotrack.cli import app
from neurotrack.render import wheel_angles

runner = CliRunner()

WIDTH, HEIGHT = 320, 240


def _env(**extra) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    env.update(extra)
    return env


def _cli(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "neurotrack.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env or _env(),
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """An 8 s run of the report preset: a third of the circle, the robot moving ~2 m in x
    and in y."""
    out = tmp_path_factory.mktemp("mj") / "run"
    res = runner.invoke(
        app,
        ["run", "report", "--out", str(out), "--set", "sim.duration=8", "--quiet", "--no-plots"],
    )
    assert res.exit_code == 0, res.output
    return out


ROWS = 6


@pytest.fixture(scope="module")
def frames(run_dir, tmp_path_factory):
    """Frames of ROWS rows spread over the run, rendered by :class:`Replay` in a fresh
    process; with the rows and the MUJOCO_GL the process ended with."""
    out = tmp_path_factory.mktemp("frames") / "frames.npz"
    script = textwrap.dedent(f"""
        import os, numpy as np
        from neurotrack import load_run
        from neurotrack.render import Replay
        result = load_run({str(run_dir)!r})
        rows = np.round(np.linspace(0, result.data.shape[0] - 1, {ROWS})).astype(int)
        with Replay(result, width={WIDTH}, height={HEIGHT}) as replay:
            images = np.stack([replay.frame(int(r)) for r in rows])
        np.savez({str(out)!r}, images=images, rows=rows)
        print(os.environ["MUJOCO_GL"])
    """)
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=_env()
    )
    assert proc.returncode == 0, proc.stderr
    with np.load(out) as f:
        return f["images"], f["rows"], proc.stdout.strip()


def _chassis(image: np.ndarray) -> np.ndarray:
    """Pixels of the chassis: the only blue in the scene (rgba 0.2 0.45 0.75; the floor is
    a near-neutral grey, the wheels black and yellow, the path red)."""
    rgb = image.astype(int)
    return rgb[..., 2] - rgb[..., 0] > 80


def _path(image: np.ndarray) -> np.ndarray:
    """Pixels of the red path (rgba 0.85 0.2 0.15), blended with the floor at its edges
    (the yellow hubs, 0.9 0.75 0.1, are not red enough)."""
    rgb = image.astype(int)
    return (rgb[..., 0] > 120) & (rgb[..., 0] - rgb[..., 1] > 50) & (rgb[..., 0] - rgb[..., 2] > 50)


def test_frames_show_the_robot_and_the_path(frames, run_dir):
    images, rows, backend = frames
    assert backend == "egl"  # chosen by the renderer: the process started without it
    assert images.shape == (ROWS, HEIGHT, WIDTH, 3)
    assert images.dtype == np.uint8
    result = load_run(run_dir)
    x, y = result["x"][rows], result["y"][rows]
    centroids = []
    for image in images:
        assert image.std() > 10.0  # not blank
        chassis = _chassis(image)
        # The camera keeps the whole robot in view: it is there, and off the borders.
        assert chassis.sum() > 500
        assert not (
            chassis[0].any() or chassis[-1].any() or chassis[:, 0].any() or chassis[:, -1].any()
        )
        # The path is ~4 m long and the robot (3.5 m × 2 m) covers part of it; the rest,
        # at ~25 pixels per metre and about a pixel wide, shows.
        assert _path(image).sum() > 20
        v, u = np.nonzero(chassis)
        centroids.append((u.mean(), v.mean()))
    centroids = np.array(centroids)
    # The camera looks along +y from above: world x runs right in the frame, world y up
    # (away).  Wherever the logged robot moved by more than 1 m, its image moved that way.
    moved = 0
    for i in range(ROWS):
        for j in range(ROWS):
            if x[j] - x[i] > 1.0:
                assert centroids[j, 0] > centroids[i, 0] + 10
                moved += 1
            if y[j] - y[i] > 1.0:
                assert centroids[j, 1] < centroids[i, 1] - 10
                moved += 1
    assert moved >= 4


def test_wheel_angles_integrate_the_wheel_speeds():
    # v linear and ω constant in t: the trapezoid rule is exact, φ = ∫ (v ± lω)/r dt.
    t = np.linspace(0.0, 2.0, 41) ** 1.5  # uneven steps
    v = 0.3 + 0.5 * t
    omega = np.full_like(t, -0.4)
    r, l = 0.2, 0.35
    phi_r, phi_l = wheel_angles(t, v, omega, r, l)
    integral_v = 0.3 * t + 0.25 * t**2
    np.testing.assert_allclose(phi_r, (integral_v + l * -0.4 * t) / r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(phi_l, (integral_v - l * -0.4 * t) / r, rtol=0, atol=1e-12)


def test_cli_writes_a_gif_of_the_frames_asked_for(run_dir, tmp_path):
    gif = tmp_path / "run.gif"
    proc = _cli("animate", str(run_dir), "--engine", "mujoco", "--out", str(gif), "--frames", "5")
    assert proc.returncode == 0, proc.stderr
    assert "5 frames written" in proc.stderr
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.size == (640, 480)  # the default
        assert im.info["duration"] == 50  # ms per frame at the default 20 fps
        sizes = {frame.size for frame in ImageSequence.Iterator(im)}
        assert im.n_frames == 5
    assert sizes == {(640, 480)}
    assert os.listdir(tmp_path) == ["run.gif"]


# .ci/run installs ffmpeg when it is missing and stops if it cannot, so there this runs.
@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffmpeg not installed (CI has it)")
def test_mp4_frames_go_to_ffmpeg(run_dir, tmp_path):
    # A real MP4 through the real ffmpeg, read back by decoding it (as tests/test_animation.py).
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    mp4 = out_dir / "run.mp4"
    proc = _cli(
        "animate",
        str(run_dir),
        "--engine",
        "mujoco",
        "--out",
        str(mp4),
        "--frames",
        "4",
        "--fps",
        "10",
        "--width",
        str(WIDTH),
        "--height",
        str(HEIGHT),
    )
    assert proc.returncode == 0, proc.stderr
    assert "4 frames written" in proc.stderr
    probe = subprocess.run(
        ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-of", "json"]
        + ["-show_entries", "stream=width,height,r_frame_rate,nb_read_frames", str(mp4)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    (info,) = json.loads(probe.stdout)["streams"]
    assert int(info["nb_read_frames"]) == 4
    assert (info["width"], info["height"]) == (WIDTH, HEIGHT)
    assert info["r_frame_rate"] == "10/1"
    assert os.listdir(out_dir) == ["run.mp4"]


@pytest.fixture
def egl(monkeypatch):
    # In-process tests import mujoco here; with EGL, as the renderer would choose, and
    # without leaving MUJOCO_GL set for later tests.
    monkeypatch.setenv("MUJOCO_GL", "egl")


@pytest.mark.parametrize(
    "size", [["--width", "1281"], ["--height", "961"], ["--width", "4000", "--height", "3000"]]
)
def test_frame_larger_than_the_offscreen_buffer_is_refused(run_dir, tmp_path, egl, size):
    out = tmp_path / "big.gif"
    res = runner.invoke(
        app,
        ["animate", str(run_dir), "--engine", "mujoco", "--out", str(out), "--frames", "3", *size],
    )
    assert res.exit_code == 2
    assert "1280 × 960" in res.output and "offscreen buffer" in res.output
    assert "Traceback" not in res.output
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--engine", "nonsense"], "nonsense"),
        (["--engine", "matplotlib", "--width", "300"], "--engine mujoco only"),
        (["--width", "8"], "--width"),
    ],
)
def test_bad_options_are_refused(run_dir, tmp_path, args, needle):
    out = tmp_path / "x.gif"
    res = runner.invoke(app, ["animate", str(run_dir), "--out", str(out), *args])
    assert res.exit_code == 2
    assert needle in res.output and "Traceback" not in res.output
    assert os.listdir(tmp_path) == []


def test_renderer_failure_names_mujoco_gl(run_dir, tmp_path, egl, monkeypatch):
    import mujoco

    def no_context(*args, **kwargs):
        raise RuntimeError("no OpenGL context")

    monkeypatch.setattr(mujoco, "Renderer", no_context)
    out = tmp_path / "x.gif"
    res = runner.invoke(
        app, ["animate", str(run_dir), "--engine", "mujoco", "--out", str(out), "--frames", "3"]
    )
    assert res.exit_code == 2
    for needle in (
        "MUJOCO_GL=egl",
        "no OpenGL context",
        "MUJOCO_GL=osmesa",
        "libosmesa6",
        "--engine matplotlib",
    ):
        assert needle in res.output
    assert "Traceback" not in res.output
    assert os.listdir(tmp_path) == []


def test_without_mujoco_the_install_command_is_given(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` now fails
    out = tmp_path / "x.gif"
    res = runner.invoke(
        app, ["animate", str(run_dir), "--engine", "mujoco", "--out", str(out), "--frames", "3"]
    )
    assert res.exit_code == 2
    assert 'pip install "neurotrack[physics]"' in res.output
    assert "Traceback" not in res.output
    assert os.listdir(tmp_path) == []
