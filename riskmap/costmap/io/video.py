"""Video and frame strip of a fused sequence: the classic and the semantic costmap side by
side, with the robot's path, the people's tracks and a legend. Sinks of the one drive path
(:func:`riskmap.costmap.pipeline.drive.fuse_to_sinks`): they only draw the frames they get.

Frames are :class:`riskmap.costmap.types.CostmapFrame` s: ``t_s`` (s), ``grid`` (may move: a
rolling window), ``semantic`` and ``classic`` (uint8 costs, row 0 = lowest y), ``robot``,
``humans`` (with ``track_id`` when tracked), ``obstacles`` (None, or the
:class:`~riskmap.costmap.layers.obstacle.ObstacleGrid` whose lethal cells are drawn in their
safety class's colour) and optionally ``paths`` and ``truth_people``. Costs are coloured as in
:mod:`riskmap.costmap.io.figure`. The MP4 is H.264 (yuv420p) through imageio-ffmpeg's own
ffmpeg binary; without an encoder a GIF (Pillow) is written instead.
"""

from __future__ import annotations

import io
import logging
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import imageio.v2 as imageio
import imageio_ffmpeg
import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from PIL import Image

from riskmap.costmap.errors import CostmapError
from riskmap.costmap.io.figure import (
    FREE_RGB,
    INSCRIBED_RGB,
    LETHAL_RGB,
    PERSON_COLOR,
    ROBOT_COLOR,
    UNKNOWN_RGB,
    class_colors,
    cost_colorbar,
    cost_rgb,
)
from riskmap.costmap.params import DEFAULT_CLASS, CostmapParams, valid_class_names  # noqa: F401
from riskmap.costmap.types import CostmapFrame, StreamWriter, floor_pose
from riskmap.utils.atomic import atomic_path, write_bytes

log = logging.getLogger(__name__)

COST_LABEL = "cost (costmap_2d)"  # the colour bar's
PLAN_COLOR = "tab:cyan"  # a path planned on the panel's map (frame.paths)
TRUTH_COLOR = "magenta"  # the people's true positions (frame.truth_people)

VIDEO_SIZE = (1280, 720)  # pixels; multiples of 16, as H.264's macroblocks want
MAX_PANEL_CELLS = 640  # larger grids are max-pooled to at most this many cells a side
_DPI = 100


class VideoError(CostmapError):
    """Bad frames or video options."""


def video_encoder() -> str | None:
    """The ffmpeg binary that writes MP4 (imageio-ffmpeg's own or one on PATH), or None."""
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


def _pool(costs: np.ndarray, f: int) -> np.ndarray:
    """Max over f x f blocks, unknown (255) only where a whole block is unknown, so thin
    obstacles and margins stay visible when a large map is shrunk."""
    if f <= 1:
        return costs
    h, w = costs.shape
    H, W = -(-h // f) * f, -(-w // f) * f
    a = np.full((H, W), -1, np.int16)
    a[:h, :w] = np.where(costs == 255, -1, costs)
    a = a.reshape(H // f, f, W // f, f).max(axis=(1, 3))
    return np.where(a < 0, 255, a).astype(np.uint8)


def _pool_mask(mask: np.ndarray, f: int) -> np.ndarray:
    if f <= 1:
        return mask
    h, w = mask.shape
    H, W = -(-h // f) * f, -(-w // f) * f
    a = np.zeros((H, W), bool)
    a[:h, :w] = mask
    return a.reshape(H // f, f, W // f, f).any(axis=(1, 3))


def _panel_rgb(costs: np.ndarray, obstacles, colors: dict) -> np.ndarray:
    """RGB float (H', W', 3) of a costmap, pooled if large, lethal cells in class colours."""
    f = max(1, math.ceil(max(costs.shape) / MAX_PANEL_CELLS))
    pooled = _pool(np.asarray(costs, np.uint8), f)
    rgb = cost_rgb(pooled)
    if obstacles is not None:
        lethal = pooled == 254
        for n in obstacles.names:  # later classes (human last) win shared cells
            if n == DEFAULT_CLASS:
                continue
            mask = _pool_mask(obstacles.mask(n), f) & lethal
            rgb[mask] = colors[n]
    return rgb


def _heading(h) -> float | None:
    vx, vy = getattr(h, "vx", None), getattr(h, "vy", None)
    if vx is not None and vy is not None and math.hypot(vx, vy) > 1e-6:
        return math.atan2(vy, vx)
    return getattr(h, "heading", None)


class _History:
    """The robot's path and each tracked person's positions up to the current frame."""

    def __init__(self):
        self.path: list[tuple[float, float]] = []
        self.tracks: dict[int, list[tuple[float, float]]] = {}

    def add(self, frame) -> None:
        robot = floor_pose(frame.robot)
        if robot is not None:
            self.path.append(robot[:2])
        for h in frame.humans or ():
            tid = getattr(h, "track_id", None)
            if tid is not None:
                self.tracks.setdefault(int(tid), []).append((float(h.x), float(h.y)))


def _legend_entries(names: Sequence[str], colors: dict, params) -> list:
    out = []
    for n in names:
        if n == DEFAULT_CLASS:
            continue
        label = n
        if params is not None and n in params.classes:
            label = f"{n} (margin {params.classes[n].inflation_radius:.1f} m)"
        out.append((Patch(facecolor=colors[n], edgecolor="k"), label))
    mid = matplotlib.colormaps["YlOrRd"](0.5)
    out += [(Patch(facecolor=LETHAL_RGB), "lethal (254)"),
            (Patch(facecolor=INSCRIBED_RGB), "inscribed (253)"),
            (Patch(facecolor=mid), "inflation 1..252"),
            (Patch(facecolor=FREE_RGB, edgecolor="0.5"), "free (0)"),
            (Patch(facecolor=UNKNOWN_RGB), "unknown (255)"),
            (Line2D([], [], color=ROBOT_COLOR, marker="+", mew=2.5, markersize=10, lw=1.5),
             "robot, path"),
            (Line2D([], [], color=PERSON_COLOR, marker="o", markersize=5, lw=1.2),
             "person, track, motion"),
            (Line2D([], [], color=PLAN_COLOR, lw=1.8), "planned path"),
            (Line2D([], [], marker="o", markersize=9, markerfacecolor="none",
                    markeredgecolor=TRUTH_COLOR, mew=1.5, linestyle="none"), "true person")]
    return out


class _Panel:
    """One costmap axes whose artists are made once and updated per frame (clearing and
    redrawing an axes costs most of a frame's time)."""

    def __init__(self, ax, colors: dict):
        self.ax, self.colors = ax, colors
        self.image = None
        self.path = ax.plot([], [], color=ROBOT_COLOR, lw=1.5, alpha=0.8)[0]
        self.tracks = LineCollection([], colors=[PERSON_COLOR], linewidths=1.2, alpha=0.8)
        ax.add_collection(self.tracks)
        self.robot = ax.plot([], [], marker="+", color=ROBOT_COLOR, markersize=14, mew=2.5,
                             linestyle="none")[0]
        self.people = ax.plot([], [], marker="o", color=PERSON_COLOR, markersize=5,
                              markeredgecolor="w", linestyle="none")[0]
        self.plan = ax.plot([], [], color=PLAN_COLOR, lw=1.8, alpha=0.9)[0]
        self.truth = ax.plot([], [], marker="o", markersize=9, markerfacecolor="none",
                             markeredgecolor=TRUTH_COLOR, mew=1.5, linestyle="none")[0]
        self.arrows: list = []
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x [m]", fontsize=8, labelpad=1)
        ax.set_ylabel("y [m]", fontsize=8, labelpad=1)

    def _arrow(self, x, y, heading, length, color) -> None:
        self.arrows.append(self.ax.arrow(x, y, length * math.cos(heading),
                                         length * math.sin(heading), color=color, width=0.03,
                                         length_includes_head=True))

    def update(self, frame, costs: np.ndarray, history: _History, plan=None) -> None:
        grid = frame.grid
        plan = np.asarray(plan if plan is not None else np.empty((0, 2)), float).reshape(-1, 2)
        self.plan.set_data(plan[:, 0], plan[:, 1])
        truth = frame.truth_people
        truth = np.asarray(truth if truth is not None else np.empty((0, 2)), float)
        self.truth.set_data(truth.reshape(-1, 2)[:, 0], truth.reshape(-1, 2)[:, 1])
        rgb = _panel_rgb(costs, frame.obstacles, self.colors)
        if self.image is None:
            self.image = self.ax.imshow(rgb, origin="lower", extent=grid.extent,
                                        interpolation="nearest", zorder=0)
        else:
            self.image.set_data(rgb)
            self.image.set_extent(grid.extent)
        xy = np.array(history.path).reshape(-1, 2)
        self.path.set_data(xy[:, 0], xy[:, 1])
        self.tracks.set_segments([np.array(t) for t in history.tracks.values() if len(t) > 1])
        for a in self.arrows:
            a.remove()
        self.arrows = []
        robot = floor_pose(frame.robot)
        if robot is not None:
            x, y, yaw = robot
            self.robot.set_data([x], [y])
            self._arrow(x, y, yaw, 0.5, ROBOT_COLOR)
        else:
            self.robot.set_data([], [])
        humans = list(frame.humans or ())
        self.people.set_data([float(h.x) for h in humans], [float(h.y) for h in humans])
        for h in humans:
            hd = _heading(h)
            if hd is not None:
                self._arrow(float(h.x), float(h.y), hd, 0.6, PERSON_COLOR)
        x0, x1, y0, y1 = grid.extent
        self.ax.set_xlim(x0, x1)  # tracks or arrows outside the map must not widen the view
        self.ax.set_ylim(y0, y1)


def _check(frame, k: int) -> None:
    for name in ("semantic", "classic"):
        a = getattr(frame, name)
        if a.shape != frame.grid.shape or a.dtype != np.uint8:
            raise VideoError(f"frame {k}: {name} must be uint8 of the grid's shape "
                             f"{frame.grid.shape}, got {a.dtype} {a.shape}")


def _class_names(frame) -> tuple[str, ...]:
    obs = frame.obstacles
    return tuple(obs.names) if obs is not None else valid_class_names()


class FrameRenderer:
    """Draws frames of one sequence into RGB uint8 images of ``size`` (W, H) pixels; keeps
    the robot's path and the people's tracks between calls."""

    def __init__(self, size: tuple[int, int] = VIDEO_SIZE, params=None, title: str = ""):
        matplotlib.use("Agg")
        w, h = size
        if w < 160 or h < 160:
            raise VideoError(f"video size {w}x{h} px is too small; at least 160x160")
        # H.264 (yuv420p) and its macroblocks want multiples of 16: round down, not resize.
        self.size = (w // 16 * 16, h // 16 * 16)
        self.params, self.title = params, title
        self.history = _History()
        self.fig = plt.figure(figsize=(self.size[0] / _DPI, self.size[1] / _DPI), dpi=_DPI)
        # fixed axes (no layout engine): every frame has exactly the same geometry
        self.axes = [self.fig.add_axes((0.05, 0.16, 0.40, 0.74)),
                     self.fig.add_axes((0.51, 0.16, 0.40, 0.74))]
        cost_colorbar(self.fig, COST_LABEL, fontsize=8, cax=self.fig.add_axes(
            (0.925, 0.22, 0.012, 0.62)))
        self._legend = None
        self._panels: list[_Panel] = []
        self._time = self.fig.text(0.5, 0.96, "", ha="center", va="center", fontsize=11,
                                   family="monospace")
        self.count = 0

    def render(self, frame) -> np.ndarray:
        _check(frame, self.count)
        if self._legend is None:
            names = _class_names(frame)
            self.colors = class_colors(names)
            entries = _legend_entries(names, self.colors, self.params)
            self._legend = self.fig.legend([e for e, _ in entries], [t for _, t in entries],
                                           loc="lower center", ncol=5, fontsize=8,
                                           frameon=False)
            classic_r = ""
            if self.params is not None:
                classic_r = f" ({self.params.classic.inflation_radius:.1f} m)"
            self.axes[0].set_title(f"classic: one margin{classic_r}", fontsize=10)
            self.axes[1].set_title("semantic: margin per safety class", fontsize=10)
            self._panels = [_Panel(ax, self.colors) for ax in self.axes]
        self.history.add(frame)
        paths = frame.paths or {}
        self._panels[0].update(frame, frame.classic, self.history, paths.get("classic"))
        self._panels[1].update(frame, frame.semantic, self.history, paths.get("semantic"))
        head = f"{self.title}   " if self.title else ""
        self._time.set_text(f"{head}t = {float(frame.t_s):6.2f} s")
        self.fig.canvas.draw()
        self.count += 1
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3])

    def close(self) -> None:
        plt.close(self.fig)


class VideoWriter(StreamWriter):
    """Streams frames into a video at ``path``, written atomically on :meth:`close`; use as
    a context manager (an error leaves no file).

    ``path`` ending in ``.mp4``: H.264 (yuv420p) at ``fps`` frames per second, ``size``
    (W, H) pixels rounded down to multiples of 16. Without an ffmpeg binary, or for a
    ``.gif`` path, a GIF (Pillow) at ``path`` with suffix ``.gif`` (:attr:`path` says which).
    ``params``: the CostmapParams whose margins the legend names.
    """

    needs_obstacles = True  # for the class colours

    def __init__(self, path: str | os.PathLike, *, fps: float = 10.0,
                 size: tuple[int, int] = VIDEO_SIZE, params=None, title: str = ""):
        path = Path(path)
        if not fps > 0:
            raise VideoError(f"fps must be positive, got {fps}")
        if path.suffix.lower() not in (".mp4", ".gif"):
            raise VideoError(f"video {path}: name it .mp4 (H.264) or .gif")
        self.gif = path.suffix.lower() == ".gif"
        if not self.gif and video_encoder() is None:
            log.warning("no ffmpeg binary (imageio-ffmpeg): writing a GIF instead of %s", path)
            self.gif = True
        self.path = path.with_suffix(".gif") if self.gif else path
        self.fps = fps
        self.renderer = FrameRenderer(size, params, title)
        self._images: list[Image.Image] = []
        self._tmp = None
        self._writer = None
        if not self.gif:
            self._atomic = atomic_path(self.path)
            self._tmp = self._atomic.__enter__()
            self._writer = imageio.get_writer(
                str(self._tmp), format="FFMPEG", mode="I", fps=fps, codec="libx264",
                pixelformat="yuv420p", quality=7, macro_block_size=16,
                ffmpeg_log_level="error")

    @property
    def count(self) -> int:
        return self.renderer.count

    def add(self, frame) -> None:
        image = self.renderer.render(frame)
        if self.gif:
            self._images.append(Image.fromarray(image))
        else:
            self._writer.append_data(image)

    def close(self) -> Path:
        """Finish the video and move it to :attr:`path`."""
        try:
            if self.count == 0:
                raise VideoError(f"{self.path}: no frames to write")
            if self.gif:
                buf = io.BytesIO()
                self._images[0].save(buf, format="GIF", save_all=True,
                                     append_images=self._images[1:],
                                     duration=max(20, int(round(1000 / self.fps))), loop=0)
                write_bytes(self.path, buf.getvalue())
            else:
                self._writer.close()
                self._writer = None
                self._atomic.__exit__(None, None, None)
            return self.path
        except BaseException:
            self.abort()
            raise
        finally:
            self.renderer.close()

    def abort(self) -> None:
        """Drop what was written; no file is left."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None
        self.renderer.close()


def write_video(path: str | os.PathLike, frames: Iterable, **options) -> Path:
    """Write ``frames`` (drawn one at a time, so a generator of fused updates streams) with
    a :class:`VideoWriter` (same options); returns the path written (``.gif`` without an
    encoder)."""
    return VideoWriter.write_all(path, frames, **options)


def strip_picks(n: int, count: int) -> list[int]:
    """Indices of ``count`` frames evenly spread over ``n`` (first and last included)."""
    count = max(1, min(count, n))
    return sorted({int(round(i)) for i in np.linspace(0, n - 1, count)})


def strip_figure(frames: Sequence, *, count: int = 4, params=None, title: str = ""):
    """The matplotlib figure of :func:`write_frame_strip` (the caller closes it)."""
    frames = list(frames)
    if not frames:
        raise VideoError("no frames for a strip")
    picks = strip_picks(len(frames), count)
    matplotlib.use("Agg")
    names = _class_names(frames[picks[0]])
    colors = class_colors(names)
    fig, axes = plt.subplots(2, len(picks), figsize=(3.0 * len(picks), 6.6), squeeze=False,
                             constrained_layout=True)
    try:
        history, k = _History(), 0
        for col, pick in enumerate(picks):
            while k <= pick:  # the path and tracks up to this frame
                history.add(frames[k])
                k += 1
            f = frames[pick]
            _check(f, pick)
            paths = f.paths or {}
            for row, (costs, name) in enumerate(((f.classic, "classic"),
                                                 (f.semantic, "semantic"))):
                ax = axes[row][col]
                _Panel(ax, colors).update(f, costs, history, paths.get(name))
                ax.set_title(f"{name}, t = {float(f.t_s):.1f} s", fontsize=9)
        entries = _legend_entries(names, colors, params)
        fig.legend([e for e, _ in entries], [t for _, t in entries], loc="outside lower center",
                   ncol=min(5, len(entries)), fontsize=8, frameon=False)
        cost_colorbar(fig, COST_LABEL, fontsize=8, ax=axes.ravel().tolist(), shrink=0.6,
                      pad=0.01, location="right")
        if title:
            fig.suptitle(title)
    except BaseException:
        plt.close(fig)
        raise
    return fig


def write_frame_strip(path: str | os.PathLike, frames: Sequence, *, count: int = 4,
                      params=None, title: str = "") -> Path:
    """PNG of ``count`` frames evenly spread over ``frames`` (:func:`strip_picks`): one
    column per frame, classic on top, semantic below, with the path and tracks up to that
    frame, metre axes, one legend and the cost colour bar; written atomically. Frames that are
    not picked need only ``t_s``, ``robot`` and ``humans`` (their costs may be None)."""
    if not list(frames):
        raise VideoError(f"{path}: no frames for a strip")
    fig = strip_figure(frames, count=count, params=params, title=title)
    try:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
    finally:
        plt.close(fig)
    return write_bytes(path, buf.getvalue())


class StripWriter(StreamWriter):
    """Streams frames into the PNG strip of :func:`write_frame_strip` (``count`` of ``n``
    frames, :func:`strip_picks`): only the picked frames keep copies of their maps."""

    needs_obstacles = True

    def __init__(self, path: str | os.PathLike, n: int, *, count: int = 4, params=None,
                 title: str = ""):
        self.path = Path(path)
        self.picks = set(strip_picks(n, count))
        self.count, self.params, self.title = count, params, title
        self._kept: list[CostmapFrame] = []

    def add(self, f: CostmapFrame) -> None:
        k = len(self._kept)
        self._kept.append(
            CostmapFrame(f.t_s, f.grid, f.semantic.copy(), f.classic.copy(), f.robot,
                         tuple(f.humans), f.obstacles, paths=f.paths,
                         truth_people=f.truth_people) if k in self.picks
            else CostmapFrame(f.t_s, f.grid, None, None, f.robot, tuple(f.humans)))

    def close(self) -> Path:
        return write_frame_strip(self.path, self._kept, count=self.count, params=self.params,
                                 title=self.title)

    def abort(self) -> None:
        self._kept = []
