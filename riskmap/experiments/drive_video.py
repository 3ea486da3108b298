"""A drive's video and frame strip drawn from the one pass over a sweep's frames
(:func:`riskmap.experiments.costmap_table.sweep_passes`): the classic map and one semantic map
(a run's, or the ground truth's) of every fused frame, with the paths Table 4 planned on them
to the goal 5 m ahead and the people's true positions.

:class:`DriveVideo` is a scorer of that pass: it reads the frame's maps from the
:class:`~riskmap.experiments.costmap_table.DriveFrame` and the plans from the
:class:`~riskmap.experiments.navigation_table.NavigationScorer` that ran before it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from riskmap.costmap.io.video import StripWriter, VideoWriter
from riskmap.costmap.types import CostmapFrame
from riskmap.experiments.costmap_table import CLASSIC, DriveFrame
from riskmap.experiments.navigation_table import GROUND_TRUTH, NavigationScorer


class DriveVideo:
    """Writes the video and/or the strip of one drive (its layout folder ``drive``) for map
    ``semantic`` (a run's name or ``GROUND_TRUTH``); ``planner``: the scorer whose plans are
    drawn (None: no paths). Files are complete once :meth:`close` returns (atomic)."""

    def __init__(self, drive: str | os.PathLike, semantic: str,
                 video: str | os.PathLike | None,
                 strip: str | os.PathLike | None = None, *, planner: NavigationScorer | None =
                 None, params=None, title: str = "", fps: float = 5.0,
                 size: tuple[int, int] = (960, 544), strip_count: int = 4):
        self.drive = Path(drive).resolve()
        self.semantic = semantic
        self.planner = planner
        self.video = (VideoWriter(video, fps=fps, size=size, params=params, title=title)
                      if video is not None else None)
        self._strip_args = (strip, strip_count, params, title)
        self.strip: StripWriter | None = None
        self.paths: dict[str, Path] = {}

    def test_frame(self, t) -> None:  # the pass's held-out frames: not drawn
        return

    def drive_frame(self, d: DriveFrame) -> None:
        if Path(d.seq.raw).resolve() != self.drive:
            return
        if self.strip is None and self._strip_args[0] is not None:
            path, count, params, title = self._strip_args
            self.strip = StripWriter(path, len(d.seq), count=count, params=params, title=title)
        truth = self.semantic == GROUND_TRUTH
        fused = d.truth if truth else d.maps[self.semantic]
        plans = (self.planner.last_drive if self.planner is not None else None) or {}
        paths = plans.get("paths", {})
        people = np.array([p.positions[d.k, :2] for p in d.seq.people.values()]).reshape(-1, 2)
        frame = CostmapFrame(
            d.frame.t_s, fused.grid, fused.semantic.copy(), d.truth.classic.copy(),
            d.frame.robot, tuple(fused.humans), fused.obstacles(),
            paths={"classic": paths.get(CLASSIC), "semantic": paths.get(self.semantic)},
            truth_people=people)
        if self.video is not None:
            self.video.add(frame)
        if self.strip is not None:
            self.strip.add(frame)

    def close(self) -> dict[str, Path]:
        if self.video is not None:
            self.paths["video"] = self.video.close()
        if self.strip is not None:
            self.paths["strip"] = self.strip.close()
        return self.paths

    def abort(self) -> None:
        if self.video is not None:
            self.video.abort()
        if self.strip is not None:
            self.strip.abort()
