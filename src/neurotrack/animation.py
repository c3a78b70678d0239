"""Result -> an animation of the run, as a GIF or MP4: :func:`animate`, the one entry point.

Two engines draw the frames. ``"matplotlib"`` (the default) is a plan view: each frame
shows the reference path (whole, faint), the true path up to the frame's row, the robot as
a body with its two wheels oriented by θ, the reference point, the estimated pose as an
arrow with its 2σ position ellipse (axis-aligned: the result holds only P_xx and P_yy), and
the time. ``"mujoco"`` replays the run in the MuJoCo scene (:mod:`neurotrack.render`,
needs the physics extra). Either way the frames are rows of the result spread evenly over
the run (:func:`neurotrack.plots.frames.frame_rows`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Ellipse, Polygon

from neurotrack import render
from neurotrack.atomic import atomic_file
from neurotrack.plots.frames import SUFFIXES, animation_writer, frame_count, frame_rows

__all__ = ["DPI", "ENGINES", "FIGSIZE", "ROBOT_FRACTION", "SUFFIXES", "animate", "frame_count"]

FIGSIZE = (5.0, 5.0)
"""Size of the animation's figure, inches."""

DPI = 80
"""Resolution of the animation: frames are FIGSIZE × DPI = 400 × 400 pixels."""

ENGINES = ("matplotlib", "mujoco")
"""What can draw the frames of :func:`animate`."""

ROBOT_FRACTION = 0.05
"""Drawn half-track (centre to wheel) as a fraction of the path's extent."""


def _rotate(points: np.ndarray, theta: float, x: float, y: float) -> np.ndarray:
    """Body-frame points (n, 2) to the world frame of a robot at (x, y, θ)."""
    c, s = np.cos(theta), np.sin(theta)
    return points @ np.array([[c, s], [-s, c]]) + (x, y)


class _Scene:
    """The figure of one animation and the artists updated from frame to frame."""

    def __init__(self, result):
        self.result = result
        x_ref, y_ref = result["x_ref"], result["y_ref"]
        self.x, self.y, self.th = result["x"], result["y"], result["theta"]
        self.x_hat, self.y_hat, self.th_hat = result["x_hat"], result["y_hat"], result["theta_hat"]
        self.two_sx = 2.0 * np.sqrt(result["P_xx"])
        self.two_sy = 2.0 * np.sqrt(result["P_yy"])
        self.x_ref, self.y_ref, self.t = x_ref, y_ref, result.t

        xs = np.concatenate([x_ref, self.x, self.x_hat])
        ys = np.concatenate([y_ref, self.y, self.y_hat])
        xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
        extent = max(np.ptp(xs), np.ptp(ys), 1e-3)

        # The robot is drawn in its own proportions (half-track l, wheel radius r) but
        # scaled so that l is a fixed fraction of the path's extent: true to size it is
        # either lost in the path or covers it.
        robot = result.scenario.robot
        lh = ROBOT_FRACTION * extent
        self.scale = lh / robot.half_track
        r = robot.wheel_radius * self.scale
        wheel_w = 0.3 * lh
        wheel = np.array(
            [[-r, -wheel_w / 2], [r, -wheel_w / 2], [r, wheel_w / 2], [-r, wheel_w / 2]]
        )
        # Each wheel is the rectangle shifted by ±l along the axle (numpy broadcasting).
        self.wheels_body = [wheel + np.array([0.0, lh]), wheel + np.array([0.0, -lh])]
        self.body_radius = 0.85 * lh
        self.nose_body = np.array([[0.0, 0.0], [self.body_radius, 0.0]])
        self.arrow_len = 1.6 * lh

        # Two figures. The static one (axes, ticks, labels, title, legend, reference
        # path) is laid out and rendered once into an image; the frames are drawn on a
        # figure holding that image and an axes without decorations at the same place,
        # so a frame costs only the few moving artists (text layout of the ticks and the
        # legend would otherwise be ~80 % of the time).
        static = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
        FigureCanvasAgg(static)
        ax = static.add_subplot()
        half = 0.5 * extent + 2.5 * lh
        cx = 0.5 * (xs.min() + xs.max())
        cy = 0.5 * (ys.min() + ys.max())
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        est = result.scenario.estimator
        est_label = (
            "oracle"
            if est.kind == "oracle"
            else est.kind.upper() + (" + KF" if est.velocity_filter == "kf" else "")
        )
        ax.set_title(
            f"{result.scenario.name}: {result.scenario.controller.kind} control, {est_label}",
            fontsize="medium",
        )
        (ref_line,) = ax.plot(x_ref, y_ref, color="0.6", lw=1.5, alpha=0.5)
        path_style = {"color": "C0", "lw": 1.4}
        ref_point_style = {"ls": "none", "marker": "x", "ms": 8, "mew": 2, "color": "C3"}
        body_style = {"facecolor": "C0", "alpha": 0.35, "edgecolor": "C0", "lw": 1.2}
        est_style = {"color": "C1"}
        handles = [
            ref_line,
            Line2D([], [], **path_style),
            Line2D([], [], **ref_point_style),
            Circle((0, 0), 1, **body_style),
            Line2D([], [], marker=">", ms=6, **est_style),
            Ellipse((0, 0), 1, 1, fill=False, edgecolor="C1"),
        ]
        labels = [
            "reference",
            "true path",
            "reference point",
            f"robot (drawn ×{self.scale:.2g})",
            f"estimate ({est_label})",
            "2σ position (axis-aligned)",
        ]
        static.legend(
            handles, labels, loc="outside lower center", ncols=3, fontsize="small", frameon=False
        )
        static.canvas.draw()
        background = np.asarray(static.canvas.buffer_rgba()).copy()

        fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="none")
        FigureCanvasAgg(fig)
        fig.figimage(background, 0, 0, origin="upper", resize=False, zorder=-1)
        ov = fig.add_axes(ax.get_position())
        ov.set_xlim(ax.get_xlim())
        ov.set_ylim(ax.get_ylim())
        ov.set_autoscale_on(False)
        ov.set_axis_off()
        self.fig, self.ax = fig, ov
        static.clear()

        (self.path,) = ov.plot([], [], **path_style)
        (self.ref_point,) = ov.plot([], [], zorder=8, **ref_point_style)
        self.body = Circle((0, 0), self.body_radius, zorder=4, **body_style)
        ov.add_patch(self.body)
        self.wheels = [
            Polygon(w, closed=True, facecolor="0.15", edgecolor="none", zorder=5)
            for w in self.wheels_body
        ]
        for w in self.wheels:
            ov.add_patch(w)
        (self.nose,) = ov.plot([], [], color="C0", lw=2.0, zorder=6)
        self.arrow = ov.quiver(
            [0.0],
            [0.0],
            [1.0],
            [0.0],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            units="xy",
            width=0.12 * lh,
            zorder=7,
            **est_style,
        )
        self.ellipse = Ellipse((0, 0), 0.0, 0.0, fill=False, edgecolor="C1", lw=1.2, zorder=7)
        ov.add_patch(self.ellipse)
        self.stamp = ov.text(
            0.02,
            0.97,
            "",
            transform=ov.transAxes,
            ha="left",
            va="top",
            family="monospace",
            zorder=9,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
        )
        self.update(0)

    def update(self, row: int) -> None:
        """Move every artist to the state at ``row``."""
        x, y, th = self.x[row], self.y[row], self.th[row]
        self.path.set_data(self.x[: row + 1], self.y[: row + 1])
        self.ref_point.set_data([self.x_ref[row]], [self.y_ref[row]])
        self.body.set_center((x, y))
        for patch, pts in zip(self.wheels, self.wheels_body, strict=False):
            patch.set_xy(_rotate(pts, th, x, y))
        nose = _rotate(self.nose_body, th, x, y)
        self.nose.set_data(nose[:, 0], nose[:, 1])
        xh, yh, thh = self.x_hat[row], self.y_hat[row], self.th_hat[row]
        self.arrow.set_offsets([[xh, yh]])
        self.arrow.set_UVC([self.arrow_len * np.cos(thh)], [self.arrow_len * np.sin(thh)])
        self.ellipse.set_center((xh, yh))
        self.ellipse.set_width(2.0 * self.two_sx[row])
        self.ellipse.set_height(2.0 * self.two_sy[row])
        self.stamp.set_text(f"t = {self.t[row]:.2f} s")


def _write_plan_view(result, out: Path, rows: np.ndarray, writer) -> None:
    """The matplotlib engine: the frames of :class:`_Scene` at ``rows``, into ``out``."""
    scene = _Scene(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    try:
        # The writer opens the file by name (Pillow and ffmpeg pick the format from the
        # suffix), so the temporary file keeps it.
        with atomic_file(out, suffix) as (fd, tmp):
            os.close(fd)
            with writer.saving(scene.fig, tmp, dpi=DPI):
                for row in rows:
                    scene.update(int(row))
                    writer.grab_frame()
    finally:
        scene.fig.clear()


def animate(
    result,
    out_path: str | os.PathLike,
    *,
    engine: str = "matplotlib",
    fps: float = 20,
    duration: float | None = None,
    max_frames: int = 200,
    width: int | None = None,
    height: int | None = None,
) -> int:
    """Write an animation of a run to ``out_path``.

    The file type follows the suffix: ``.gif`` through Pillow
    (``matplotlib.animation.PillowWriter``), ``.mp4`` through ffmpeg
    (``FFMpegWriter``, only if ffmpeg is installed;
    :func:`neurotrack.plots.frames.animation_writer`). Frames are
    :func:`frame_count` rows spread evenly over the run
    (:func:`neurotrack.plots.evenly_spaced_rows`), played at ``fps``. The file is written
    to a temporary file in the same directory, which then replaces ``out_path`` in one
    rename; on failure nothing is left behind.

    With ``engine="matplotlib"`` each frame is the plan view of the module docstring,
    FIGSIZE × DPI pixels. The robot is drawn in the proportions of ``scenario.robot``
    (wheels at ±half_track, wheel length 2·wheel_radius) but scaled so that its half-track
    is :data:`ROBOT_FRACTION` of the path's extent; the legend gives the scale. With
    ``engine="mujoco"`` each frame is the run replayed in the MuJoCo scene
    (:class:`neurotrack.render.Replay`), ``width`` × ``height`` pixels, stamped with its
    time.

    Parameters
    ----------
    result : neurotrack.result.Result
    out_path : path
        Ends in ``.gif`` or ``.mp4``; its directory is created if needed.
    engine : {"matplotlib", "mujoco"}
        What draws the frames (:data:`ENGINES`).
    fps : float
        Frames per second, > 0.
    duration : float, optional
        Length of the animation, s; sets the frame count to ``round(duration·fps)``
        (capped by ``max_frames`` and the number of rows).
    max_frames : int
        Upper bound on the frame count.
    width, height : int, optional
        Frame size, pixels, for the MuJoCo engine only (default
        :data:`neurotrack.render.DEFAULT_WIDTH` × :data:`neurotrack.render.DEFAULT_HEIGHT`);
        even for ``.mp4``.

    Returns
    -------
    int
        The number of frames written.

    Raises
    ------
    ValueError
        For another engine, another suffix, ``.mp4`` without ffmpeg, a non-positive
        ``fps``, ``duration`` or ``max_frames``, a frame size with the matplotlib engine,
        or (MuJoCo) a frame larger than the offscreen buffer or, for ``.mp4``, of an odd
        width or height.
    ImportError
        For the MuJoCo engine without the ``mujoco`` package.
    neurotrack.render.RenderError
        When MuJoCo cannot render offscreen.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown animation engine {engine!r}: use one of {', '.join(ENGINES)}")
    if engine == "matplotlib" and (width is not None or height is not None):
        raise ValueError(
            "width and height apply to the mujoco engine only (the matplotlib "
            "frames have a fixed size)"
        )
    out = Path(out_path)
    writer = animation_writer(out.suffix.lower(), fps)
    rows = frame_rows(result.data.shape[0], fps=fps, duration=duration, max_frames=max_frames)
    if engine == "mujoco":
        width = render.DEFAULT_WIDTH if width is None else width
        height = render.DEFAULT_HEIGHT if height is None else height
        if out.suffix.lower() == ".mp4" and (width % 2 or height % 2):
            # ffmpeg's H.264 in yuv420p halves the chroma resolution; matplotlib's
            # writer would crop an odd frame by a pixel without a word.
            raise ValueError(
                f"width {width} x height {height}: an .mp4 frame needs an even width and "
                "height (ffmpeg's H.264 encoding)"
            )
        render.write_replay(result, out, rows, writer, fps=fps, width=width, height=height)
    else:
        _write_plan_view(result, out, rows, writer)
    return int(rows.size)
