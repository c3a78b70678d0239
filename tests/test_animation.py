"""Animations: the frame count asked for, the frame size of the figure, atomic files, a real
MP4 read back with ffprobe, and clear errors for file types that cannot be written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest
from matplotlib import animation as mpl_animation
from PIL import Image

import neurotrack as nt
from neurotrack import animation


@pytest.fixture(scope="module")
def short_run():
    return nt.simulate(nt.load_scenario("report", overrides={"sim.duration": 3.0}))


@pytest.fixture(scope="module")
def tiny_kinematic_run():
    return nt.simulate(
        nt.load_scenario(
            "report",
            overrides={"sim.duration": 0.1, "sim.mode": "kinematic", "estimator.kind": "oracle"},
        )
    )


def _frames(path) -> tuple[int, tuple[int, int]]:
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames, im.size


def _expected_size() -> tuple[int, int]:
    w, h = animation.FIGSIZE
    return round(w * animation.DPI), round(h * animation.DPI)


def test_gif_has_the_frames_asked_for(short_run, tmp_path):
    out = tmp_path / "run.gif"
    n = animation.animate(short_run, out, max_frames=24)
    assert n == 24
    assert out.stat().st_size > 1000
    # Pillow merges identical consecutive frames, so this also checks every frame moved.
    assert _frames(out) == (24, _expected_size())
    assert os.listdir(tmp_path) == ["run.gif"]
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask


def test_duration_sets_the_frame_count(short_run, tmp_path):
    out = tmp_path / "d.gif"
    n = animation.animate(short_run, out, fps=10, duration=1.2)
    assert n == 12
    assert _frames(out)[0] == 12
    with Image.open(out) as im:
        assert im.info["duration"] == 100  # ms per frame at 10 fps


def test_frames_capped_by_rows(tiny_kinematic_run, tmp_path):
    # 11 rows: asking for 200 frames gives one per row; the oracle's zero-size ellipse
    # and the kinematic run's missing torques draw without error.
    out = tmp_path / "k.gif"
    n = animation.animate(tiny_kinematic_run, out)
    rows = tiny_kinematic_run.data.shape[0]
    assert rows == 11
    assert n == rows
    assert _frames(out) == (rows, _expected_size())


def test_frame_count():
    assert animation.frame_count(3001) == 200
    assert animation.frame_count(3001, max_frames=50) == 50
    assert animation.frame_count(150) == 150
    assert animation.frame_count(3001, fps=20, duration=3.0) == 60
    assert animation.frame_count(3001, fps=10, duration=1.29) == 13  # rounded, not cut
    assert animation.frame_count(3001, fps=20, duration=30.0) == 200
    assert animation.frame_count(3001, fps=20, duration=30.0, max_frames=1000) == 600
    assert animation.frame_count(40, fps=20, duration=30.0, max_frames=1000) == 40
    assert animation.frame_count(3001, fps=20, duration=0.01) == 1
    for bad in ({"fps": 0}, {"max_frames": 0}, {"duration": -1.0}):
        with pytest.raises(ValueError):
            animation.frame_count(100, **bad)


def test_existing_file_is_replaced(short_run, tmp_path):
    out = tmp_path / "run.gif"
    out.write_bytes(b"old")
    assert animation.animate(short_run, out, max_frames=5) == 5
    assert _frames(out)[0] == 5
    assert os.listdir(tmp_path) == ["run.gif"]


@pytest.mark.parametrize("name", ["run.png", "run.avi", "run", "run.gif.txt"])
def test_bad_suffix_is_refused(short_run, tmp_path, name):
    with pytest.raises(ValueError, match=r"\.gif.*\.mp4"):
        animation.animate(short_run, tmp_path / name, max_frames=3)
    assert os.listdir(tmp_path) == []


def probe(path) -> dict:
    """What ffprobe finds in a video file: its first video stream, frames counted by
    decoding them (not the container's claim)."""
    out = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=codec_type,width,height,r_frame_rate,avg_frame_rate,nb_read_frames",
            "-show_entries",
            "format=format_name",
            "-of",
            "json",
            str(path),
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    info = json.loads(out.stdout)
    (stream,) = info["streams"]
    return {**stream, "format_name": info["format"]["format_name"]}


# .ci/run installs ffmpeg when it is missing and stops if it cannot, so there these run.
needs_ffmpeg = pytest.mark.skipif(
    shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
    reason="ffmpeg/ffprobe not installed (CI installs them)",
)


@needs_ffmpeg
@pytest.mark.parametrize("fps, frames", [(10, 12), (25, 7)])
def test_mp4_has_the_frames_size_and_rate_asked_for(short_run, tmp_path, fps, frames):
    out = tmp_path / "run.mp4"
    assert animation.animate(short_run, out, fps=fps, max_frames=frames) == frames
    info = probe(out)
    assert "mp4" in info["format_name"].split(",")
    assert info["codec_type"] == "video"
    assert int(info["nb_read_frames"]) == frames
    assert (info["width"], info["height"]) == _expected_size()
    assert info["r_frame_rate"] == info["avg_frame_rate"] == f"{fps}/1"
    assert os.listdir(tmp_path) == ["run.mp4"]


@pytest.mark.parametrize("size", [(321, 240), (320, 241)])
def test_mp4_of_odd_size_is_refused(short_run, tmp_path, monkeypatch, size):
    # Refused before anything is rendered, so this needs neither MuJoCo nor ffmpeg.
    monkeypatch.setattr(mpl_animation.writers, "is_available", lambda name: True)
    with pytest.raises(ValueError, match=rf"width {size[0]} x height {size[1]}.*even"):
        animation.animate(
            short_run, tmp_path / "run.mp4", engine="mujoco", width=size[0], height=size[1]
        )
    assert os.listdir(tmp_path) == []


def test_mp4_without_ffmpeg(short_run, tmp_path, monkeypatch):
    monkeypatch.setattr(mpl_animation.writers, "is_available", lambda name: False)
    with pytest.raises(ValueError, match="ffmpeg.*not found.*gif"):
        animation.animate(short_run, tmp_path / "run.mp4", max_frames=3)
    assert os.listdir(tmp_path) == []


def test_failure_leaves_no_temp_file(short_run, tmp_path, monkeypatch):
    out = tmp_path / "run.gif"
    out.write_bytes(b"old")

    def broken(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(mpl_animation.PillowWriter, "finish", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        animation.animate(short_run, out, max_frames=3)
    assert os.listdir(tmp_path) == ["run.gif"]
    assert out.read_bytes() == b"old"
