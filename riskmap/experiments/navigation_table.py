"""Table 4: navigation over the costmaps. Paths planned on every map and scored on the ground
truth (``tools/eval_navigation.py``).

The maps of a frame are the classic one (one margin, no detections), each run's semantic map
from its detections (at its operating points) and the ground truth's semantic map (true
masks: the upper bound). The planner is Nav2 Smac Planner 2D's cost model
(:mod:`riskmap.navigation.planner`, ``cost_travel_multiplier`` 2.0, ``allow_unknown``). Every
path is scored on the ground truth (:mod:`riskmap.navigation.scoring`), never on its own map.

Problems:

- *test frames* (a): every held-out frame of Table 3 (a 20 m map centred on the camera), from
  the robot (the camera's floor cell) to :data:`GOALS_PER_FRAME` goals drawn (seeded per
  frame) in the truth's known free space 4-9 m ahead (within 90 deg of the heading); a goal
  *passes people* when its straight line comes within 1 m of a true person's cell;
- *scenario drives* (b): at every frame of each rendered drive, from the robot's pose to the
  path point :data:`DRIVE_AHEAD_M` m ahead (the first one beyond that the truth does not
  block), on the fused maps of that frame. Its true people are the renderer's positions at
  the frame (:data:`BODY_RADIUS_M` discs), seen or not.

Figures (per map, over the problems; 95 % bootstrap intervals over frames, paired differences
on the same resamples): success (a path, no cell of it inscribed or lethal in the truth),
collision (a cell of it a true obstacle), the share of problems whose path keeps >= 1 m from
every true person, the minimum distance to a person (m, mean over found paths), the share of
path length within 0.5 m and 1.0 m of a person, the minimum clearance to static obstacles,
the path length over the ground-truth map's and over the classic map's path for the same
problem, the ground-truth cost regret (% over the truth map's own path, Smac's cost on the
truth) and the median planning time per problem (the planner built and searched, in ms).
"""

from __future__ import annotations

import math
import os
import time
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from riskmap.costmap.costs import INSCRIBED, LETHAL
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.params import RESOLUTION_M
from riskmap.data.sequence import SequenceError, read_sequence
from riskmap.engine.bootstrap import interval, resample_counts
from riskmap.experiments.costmap_table import (
    CLASSIC,
    CostmapTableError,
    DriveFrame,
    TestFrameMaps,
    drive_folders,
    lookup_pairs,
    same_figures,
    sweep_passes,
    tex_number,
)
from riskmap.experiments.tables.formats import latex_document
from riskmap.navigation.figure import write_paths_figure
from riskmap.navigation.planner import (
    DEFAULT_PARAMS,
    GridPlanner,
    PlannerParams,
    as_cell,
)
from riskmap.navigation.scoring import (
    TruthScene,
    distance_to,
    draw_goals,
    passes_person,
    score_path,
)
from riskmap.utils.atomic import beside, write_text

GROUND_TRUTH = "ground truth"
GOALS_PER_FRAME = 8
GOAL_RANGE_M = (4.0, 9.0)
PASS_WITHIN_M = 1.0
CLEAR_M = 1.0
DRIVE_AHEAD_M = 5.0
# How much farther along the path (m) a drive goal may move past a blocked point, and by what.
DRIVE_AHEAD_SLACK_M, DRIVE_AHEAD_STEP_M = 3.0, 0.25
# A person's body around the renderer's feet position (m; the figures are about 0.5 m wide).
BODY_RADIUS_M = 0.25
TEST, DRIVES = "test frames", "scenario drives"
SUBSETS = ("all", "passing")
METRICS = ("success", "collision", "clear_1m", "min_person_m", "within_05", "within_10",
           "min_static_m", "length_ratio", "length_vs_classic", "regret_pct")
PERCENT = {"success", "collision", "clear_1m", "within_05", "within_10", "person_gain"}


class NavigationTableError(ValueError):
    """Bad input to Table 4 (a setting, a drive); the message names it."""


@dataclass
class Example:
    """The passing problem drawn in the figure: its maps, paths, true people and cells."""

    contrast: float
    title: str
    grid: GridSpec
    maps: dict[str, np.ndarray]
    paths: dict[str, np.ndarray | None]
    persons: np.ndarray
    start: tuple[int, int]
    goal: tuple[int, int]


@dataclass
class NavigationScorer:
    """Table 4's problems, frame by frame (the scorer protocol of
    :func:`riskmap.experiments.costmap_table.sweep_passes`): :meth:`test_frame` plans problems
    (a), :meth:`drive_frame` problems (b); :attr:`records` holds one row per problem and map.
    ``figure_run``: the run whose map the passing example shows (default: the first run)."""

    planner: PlannerParams = DEFAULT_PARAMS
    goals_per_frame: int = GOALS_PER_FRAME
    goal_range: tuple[float, float] = GOAL_RANGE_M
    seed: int = 0
    figure_run: str | None = None
    records: list[dict] = field(default_factory=list)
    example: Example | None = None
    # the last drive frame's plans: unit, map -> (N, 2) world xy or None, true people (P, 2)
    last_drive: dict | None = None
    # per source: problems left out because the robot already stands where the truth is
    # inscribed or lethal (a person within the keep-out radius of the pre-rendered robot):
    # no planner may start there (Smac's "start occupied")
    start_blocked: dict = field(default_factory=dict)

    def __post_init__(self):
        self.planner.check()
        lo, hi = self.goal_range
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise NavigationTableError(f"--goal-range {lo},{hi}: expected 0 < MIN <= MAX metres")
        if hi > 10.0 - 1e-9:  # the held-out frames' maps reach 10 m from the camera
            raise NavigationTableError(f"--goal-range {lo:g},{hi:g}: goals farther than 10 m "
                                       "lie outside the 20 m x 20 m map of a held-out frame; "
                                       "keep MAX below 10")
        if not 1 <= self.goals_per_frame <= 1000:
            raise NavigationTableError(f"--goals {self.goals_per_frame}: expected 1..1000 goals "
                                       "per frame")

    # ------------------------------------------------------------------------ problems

    def _plan(self, maps: dict[str, np.ndarray], resolution: float, start, goals):
        """Per map its paths to ``goals`` and the milliseconds per problem."""
        out = {}
        for name, costs in maps.items():
            t0 = time.perf_counter()
            paths = GridPlanner(costs, resolution, self.planner).plan(start, goals)
            out[name] = (paths, 1000 * (time.perf_counter() - t0) / max(1, len(goals)))
        return out

    def _score(self, source: str, unit: str, scenario: str, truth: TruthScene, start, goals,
               passing: list[bool], planned: dict) -> None:
        gt_scores = [score_path(p, truth, self.planner) if p is not None else None
                     for p in planned[GROUND_TRUTH][0]]
        classic_paths = planned[CLASSIC][0]
        for name, (paths, ms) in planned.items():
            for i, path in enumerate(paths):
                s = score_path(path, truth, self.planner)
                gt = gt_scores[i]
                cl = classic_paths[i]
                both = path is not None and gt is not None
                regret = (100.0 * (s.truth_cost - gt.truth_cost) / gt.truth_cost
                          if both and math.isfinite(s.truth_cost) and gt.truth_cost > 0
                          and math.isfinite(gt.truth_cost) else math.nan)
                self.records.append({
                    "source": source, "unit": unit, "scenario": scenario, "goal": i,
                    "passing": bool(passing[i]), "map": name, "found": s.found,
                    "success": s.success, "collision": s.collision,
                    "min_person_m": s.min_person_m, "length_m": s.length_m,
                    "within_05_m": s.within_05_m, "within_10_m": s.within_10_m,
                    "min_static_m": s.min_static_m, "truth_cost": s.truth_cost,
                    "length_ratio": s.length_m / gt.length_m if both and gt.length_m > 0
                    else math.nan,
                    "length_vs_classic": s.length_m / cl.length_m
                    if path is not None and cl is not None and cl.length_m > 0 else math.nan,
                    "regret_pct": regret, "plan_ms": ms})

    def _maps(self, classic, truth, runs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {CLASSIC: classic, **runs, GROUND_TRUTH: truth}

    def test_frame(self, t: TestFrameMaps) -> None:
        gt = t.truth
        grid = gt.grid
        truth = TruthScene(gt.semantic, gt.obstacles.bits != 0, gt.obstacles.mask("human"),
                           gt.obstacles.mask("static"), grid.resolution)
        robot = gt.robot
        start = _cell(grid, robot.x, robot.y)
        rng = np.random.default_rng([self.seed, zlib.crc32(t.frame.stem.encode())])
        goals = draw_goals(gt.semantic, grid, (robot.x, robot.y), robot.yaw, rng,
                           self.goals_per_frame, self.goal_range)
        if start is None or not goals or self._blocked(TEST, truth, start, len(goals)):
            return
        passing = [passes_person(start, g, truth, PASS_WITHIN_M) for g in goals]
        maps = self._maps(gt.classic, gt.semantic, {r: m.semantic for r, m in t.maps.items()})
        planned = self._plan(maps, grid.resolution, start, goals)
        self._score(TEST, t.frame.stem, "", truth, start, goals, passing, planned)
        self._keep_example(t.frame.stem, grid, maps, planned, truth, start, goals, passing)

    def drive_frame(self, d: DriveFrame) -> None:
        seq, k = d.seq, d.k
        if not seq.people:
            check_drives([seq.raw])
        grid = d.truth.grid
        obstacles = d.truth.obstacles()
        people_xy = np.array([p.positions[k, :2] for p in seq.people.values()]).reshape(-1, 2)
        persons = _discs(grid, people_xy, BODY_RADIUS_M)
        self.last_drive = None
        truth = TruthScene(d.truth.semantic, obstacles.bits != 0, persons,
                           obstacles.mask("static"), grid.resolution)
        start = _cell(grid, d.frame.robot.x, d.frame.robot.y)
        goal = self._drive_goal(d, truth)
        if start is None or goal is None or self._blocked(DRIVES, truth, start, 1):
            return
        maps = self._maps(d.truth.classic, d.truth.semantic,
                          {r: f.semantic for r, f in d.maps.items()})
        planned = self._plan(maps, grid.resolution, start, [goal])
        unit = f"{seq.raw.name}/{seq.stems[k]}"
        self.last_drive = {"unit": unit, "truth_people": people_xy, "paths": {
            m: None if p[0][0] is None else _world(grid, p[0][0].cells)
            for m, p in planned.items()}}
        self._score(DRIVES, unit, seq.scenario or "", truth, start, [goal],
                    [passes_person(start, goal, truth, PASS_WITHIN_M)], planned)

    def _blocked(self, source: str, truth: TruthScene, start, problems: int) -> bool:
        """Whether the robot already stands where no path may start or keep its clearance: a
        start cell the truth makes inscribed or lethal (unknown, 255, may be left), or within
        CLEAR_M of a true person (the pre-rendered robot of a drive does not avoid people).
        Such problems are left out, and counted."""
        if truth.costmap[start] not in (INSCRIBED, LETHAL) \
                and truth.person_m[start] > CLEAR_M + 1e-9:
            return False
        self.start_blocked[source] = self.start_blocked.get(source, 0) + problems
        return True

    def _drive_goal(self, d: DriveFrame, truth: TruthScene):
        """The first path point at least DRIVE_AHEAD_M ahead whose truth cost is < 253; None
        where there is none before the end of the drive's path."""
        extra = 0.0
        while extra <= DRIVE_AHEAD_SLACK_M + 1e-9:
            try:
                xy = d.seq.point_ahead(d.k, DRIVE_AHEAD_M + extra)
            except SequenceError:  # no path samples: the render is too old
                raise
            except ValueError:  # past the path's end (a late frame, the points before blocked)
                return None
            cell = _cell(d.truth.grid, *xy)
            if cell is not None and truth.costmap[cell] < 253:
                return cell
            extra += DRIVE_AHEAD_STEP_M
        return None

    def _keep_example(self, stem, grid, maps, planned, truth, start, goals, passing) -> None:
        """Keep the passing problem with the largest gain of the truth's path over the
        classic one in distance to people, where the figure run's path is found."""
        run = self.figure_run or next((m for m in maps if m not in (CLASSIC, GROUND_TRUTH)),
                                      None)
        if run is None or run not in planned:
            return
        for i, p in enumerate(passing):
            gt, cl, mo = (planned[m][0][i] for m in (GROUND_TRUTH, CLASSIC, run))
            if not p or gt is None or cl is None or mo is None:
                continue
            contrast = (score_path(gt, truth, self.planner).min_person_m
                        - score_path(cl, truth, self.planner).min_person_m)
            if not math.isfinite(contrast) or (self.example and contrast <= self.example.contrast):
                continue
            self.example = Example(
                contrast, f"held-out frame {stem}", grid,
                {CLASSIC: maps[CLASSIC].copy(), run: maps[run].copy(),
                 GROUND_TRUTH: maps[GROUND_TRUTH].copy()},
                {CLASSIC: cl.cells, run: mo.cells, GROUND_TRUTH: gt.cells},
                truth.persons.copy(), start, goals[i])

    def write_example(self, path: str | os.PathLike) -> Path | None:
        """The passing problem's figure (classic, the run's and the truth's paths), or None
        when no passing problem had all three paths."""
        ex = self.example
        if ex is None:
            return None
        person_m = distance_to(ex.persons, ex.grid.resolution)
        dist = {m: float(person_m[p[1:, 0], p[1:, 1]].min()) if p is not None and len(p) > 1
                else float("nan") for m, p in ex.paths.items()}
        return write_paths_figure(path, ex.grid, ex.maps, ex.paths, ex.persons, ex.start,
                                  ex.goal, f"a problem that passes a person ({ex.title}): "
                                  "paths planned on each map", distances=dist)

    # ------------------------------------------------------------------------ the table

    def frame(self, resamples: int = 1000, seed: int = 0) -> pd.DataFrame:
        """Table 4's long DataFrame (:func:`table4_frame`), with the problems left out for a
        blocked start as rows of metric ``start_blocked`` (map "-")."""
        if not self.records:
            raise CostmapTableError("Table 4: no problem to plan (no frame had free goals)")
        df = table4_frame(pd.DataFrame(self.records), resamples, seed)
        extra = [{"source": src, "subset": "all", "map": "-", "metric": "start_blocked",
                  "value": float(n), "lo": math.nan, "hi": math.nan, "problems": n,
                  "frames": 0} for src, n in self.start_blocked.items()]
        return pd.concat([df, pd.DataFrame(extra)], ignore_index=True) if extra else df


def _cell(grid: GridSpec, x: float, y: float):
    row, col = (int(v) for v in grid.world_to_cell(x, y))
    try:
        return as_cell((row, col), grid.shape)
    except ValueError:
        return None


def _world(grid: GridSpec, cells: np.ndarray) -> np.ndarray:
    """(N, 2) world (x, y) m of cell centres (N, 2) (row, col)."""
    cells = np.asarray(cells, float).reshape(-1, 2)
    return np.column_stack(grid.centre_xy(cells[:, 0], cells[:, 1]))


def _discs(grid: GridSpec, centres, radius: float) -> np.ndarray:
    """Bool grid of the cells whose centre lies within ``radius`` m of any centre (x, y)."""
    out = np.zeros(grid.shape, bool)
    xs, ys = grid.cell_centres()
    for cx, cy in centres:
        c0, c1 = np.searchsorted(xs, [cx - radius, cx + radius])
        r0, r1 = np.searchsorted(ys, [cy - radius, cy + radius])
        if c0 >= c1 or r0 >= r1:
            continue
        d2 = (xs[None, c0:c1] - cx) ** 2 + (ys[r0:r1, None] - cy) ** 2
        out[r0:r1, c0:c1] |= d2 <= radius ** 2 + 1e-12
    return out


# ---------------------------------------------------------------------------- statistics

def _num_den(sub: pd.DataFrame, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """Per problem row the numerator and denominator of ``metric``'s pooled figure."""
    found = sub["found"].to_numpy(bool)
    if metric in ("success", "collision"):
        return sub[metric].to_numpy(float), np.ones(len(sub))
    if metric == "clear_1m":
        return (found & (sub["min_person_m"].to_numpy(float) >= CLEAR_M - 1e-9)).astype(float), \
            np.ones(len(sub))
    if metric in ("within_05", "within_10"):
        length = np.where(found, sub["length_m"].to_numpy(float), 0.0)
        return np.nan_to_num(sub[f"{metric}_m"].to_numpy(float)), length
    v = sub[metric].to_numpy(float)
    ok = found & np.isfinite(v)
    return np.where(ok, v, 0.0), ok.astype(float)


def _pooled(nd: tuple[np.ndarray, np.ndarray], weights: np.ndarray | None):
    """(pooled value, its bootstrap samples or None) of per-unit (numerators, denominators)."""
    num, den = nd
    value = num.sum() / den.sum() if den.sum() > 0 else math.nan
    if weights is None:
        return value, None
    with np.errstate(invalid="ignore", divide="ignore"):
        return value, (weights @ num) / (weights @ den)


def _row(source, subset, frames, map_name, metric, value, samples, problems) -> dict:
    lo, hi = interval(samples) if samples is not None else (math.nan, math.nan)
    scale = 100.0 if metric.removesuffix("_diff") in PERCENT else 1.0
    return {"source": source, "subset": subset, "map": map_name, "metric": metric,
            "value": scale * value, "lo": scale * lo, "hi": scale * hi, "problems": problems,
            "frames": frames}


def table4_frame(records: pd.DataFrame, resamples: int = 1000, seed: int = 0) -> pd.DataFrame:
    """One row per (source, subset, map, metric): the pooled value over the problems, its 95 %
    bootstrap interval over frames (``lo``, ``hi``), ``problems`` and ``frames``; metrics
    ending ``_diff`` are paired differences (map "A - B": each map − classic, safety − lookup),
    ``person_gain`` is (map − classic) / (ground truth − classic) of ``min_person_m``, and
    ``plan_ms`` the median planning time per problem (no interval)."""
    rows = []
    for source in dict.fromkeys(records["source"]):
        src = records[records["source"] == source]
        units = list(dict.fromkeys(src["unit"]))
        index = {u: i for i, u in enumerate(units)}
        weights = resample_counts(len(units), resamples, seed) if resamples else None
        maps = list(dict.fromkeys(src["map"]))
        for subset in SUBSETS:
            sel = src if subset == "all" else src[src["passing"]]
            if sel.empty:
                continue
            per = {}  # (map, metric) -> per-unit (num, den)
            for m in maps:
                sm = sel[sel["map"] == m]
                u = sm["unit"].map(index).to_numpy(int)
                for metric in METRICS:
                    num, den = _num_den(sm, metric)
                    per[m, metric] = (np.bincount(u, num, len(units)),
                                      np.bincount(u, den, len(units)))

            frames = int(sel["unit"].nunique())

            def add(map_name, metric, value, samples, problems, at=(source, subset, frames)):
                rows.append(_row(*at, map_name, metric, value, samples, problems))

            stats = {}
            for m in maps:
                n = int((sel["map"] == m).sum())
                for metric in METRICS:
                    stats[m, metric] = _pooled(per[m, metric], weights)
                    add(m, metric, *stats[m, metric], n)
                add(m, "plan_ms", float(sel[sel["map"] == m]["plan_ms"].median()), None, n)
            pairs = [*((m, CLASSIC) for m in maps if m != CLASSIC), *lookup_pairs(maps)]
            for a, b in pairs:
                for metric in METRICS:
                    va, sa = stats[a, metric]
                    vb, sb = stats[b, metric]
                    add(f"{a} - {b}", f"{metric}_diff", va - vb,
                        None if sa is None else sa - sb, int((sel["map"] == a).sum()))
            gv, gs = stats[GROUND_TRUTH, "min_person_m"]
            cv, cs = stats[CLASSIC, "min_person_m"]
            for m in maps:
                if m in (CLASSIC, GROUND_TRUTH):
                    continue
                mv, ms = stats[m, "min_person_m"]
                with np.errstate(invalid="ignore", divide="ignore"):
                    value = (mv - cv) / (gv - cv) if gv != cv else math.nan
                    samples = None if ms is None else (ms - cs) / (gs - cs)
                add(m, "person_gain", value, samples, int((sel["map"] == m).sum()))
    return pd.DataFrame(rows)


def scenario_lengths(records: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and map: the mean path length (m) over the drive's problems where every
    map found a path, and the problems counted (the narrow-aisle check)."""
    drives = records[(records["source"] == DRIVES) & records["found"]]
    if drives.empty:
        return pd.DataFrame(columns=["scenario", "map", "length_m", "problems"])
    key = ["unit", "goal"]
    n_maps = drives["map"].nunique()
    complete = drives.groupby(key)["map"].transform("nunique") == n_maps
    d = drives[complete]
    out = d.groupby(["scenario", "map"], sort=False).agg(
        length_m=("length_m", "mean"), problems=("length_m", "size")).reset_index()
    return out


# ---------------------------------------------------------------------------- formats

COLUMNS = [("success", "success %"), ("collision", "collision %"),
           ("clear_1m", ">= 1 m from people %"), ("min_person_m", "min. person dist. m"),
           ("within_10", "path within 1 m of people %"),
           ("within_05", "within 0.5 m %"), ("min_static_m", "min. static clearance m"),
           ("length_vs_classic", "length / classic"), ("regret_pct", "truth-cost regret %")]
NOTE = ("Paths planned with Nav2 Smac Planner 2D's cost (8-connected, step L*(1 + 2 c/252), "
        "cells >= 253 never entered, unknown allowed) on each map and scored on the ground "
        "truth: success = a path none of whose cells is inscribed or lethal in the truth; "
        "collision = a cell of it on a true obstacle; person distances from the path's cells "
        "to the nearest true person cell (test frames: the person's visible cells; drives: a "
        "0.25 m disc at the renderer's position); [lo, hi] 95 % bootstrap interval over frames.")


def _fmt(value, lo=math.nan, hi=math.nan, metric: str = "", interval_: bool = True) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    digits = 2 if metric.removesuffix("_diff").endswith("_m") or "length" in metric \
        or metric == "person_gain" else 1
    sign = "+" if metric.endswith("_diff") else ""
    v = f"{value:{sign}.{digits}f}".replace("-", "−")
    if interval_ and math.isfinite(lo):
        v += f" [{lo:.{digits}f}, {hi:.{digits}f}]".replace("-", "−")
    return v


def _get(df, **match):
    sel = df
    for k, v in match.items():
        sel = sel[sel[k] == v]
    return None if sel.empty else sel.iloc[0]


def _cell_text(df, map_name, metric, interval_=True) -> str:
    r = _get(df, map=map_name, metric=metric)
    return "–" if r is None else _fmt(r["value"], r["lo"], r["hi"], metric, interval_)


def to_markdown(df: pd.DataFrame) -> str:
    """Table 4 as Markdown: per source and subset, the figures per map, the paired
    differences, and each run's gain in distance to people relative to the truth's."""
    parts = []
    for source in dict.fromkeys(df["source"]):
        for subset in SUBSETS:
            sub = df[(df["source"] == source) & (df["subset"] == subset)]
            if sub.empty:
                continue
            if _get(sub, map=CLASSIC, metric="success") is None:
                continue
            problems = int(_get(sub, map=CLASSIC, metric="success")["problems"])
            frames = int(sub["frames"].iloc[0])
            what = "every problem" if subset == "all" else \
                f"problems whose straight line passes within {PASS_WITHIN_M:g} m of a person"
            blocked = _get(df, source=source, metric="start_blocked")
            left = (f"; {int(blocked['value'])} left out: the robot stood inside the truth's "
                    f"253 cells or within {CLEAR_M:g} m of a person" if blocked is not None
                    and subset == "all" else "")
            parts.append(f"### Table 4, {source}: {what} ({problems} problems, {frames} "
                         f"frames{left})\n")
            maps = [m for m in dict.fromkeys(sub[sub["metric"] == "success"]["map"])]
            rows = [[m, *(_cell_text(sub, m, k) for k, _ in COLUMNS),
                     _cell_text(sub, m, "plan_ms", False)] for m in maps]
            parts.append(_md(["map", *(h for _, h in COLUMNS), "plan ms"], rows))
            diffs = [m for m in dict.fromkeys(sub[sub["metric"] == "success_diff"]["map"])]
            if diffs:
                drows = [[m, *(_cell_text(sub, m, f"{k}_diff") for k, _ in COLUMNS)]
                         for m in diffs]
                parts.append(f"\nPaired differences ({source}, {subset}):\n")
                parts.append(_md(["difference", *(h for _, h in COLUMNS)], drows))
            gains = [m for m in dict.fromkeys(sub[sub["metric"] == "person_gain"]["map"])]
            if gains:
                parts.append("\nGain in minimum person distance over classic, as a share of "
                             "the ground truth's gain: " + "; ".join(
                                 f"{m} {_cell_text(sub, m, 'person_gain')}" for m in gains))
            parts.append("")
    parts.append(NOTE)
    return "\n".join(parts) + "\n"


def _md(head, rows) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _tex(s: str) -> str:
    return (s.replace("_", r"\_").replace("%", r"\%").replace("–", "--").replace(" - ", " $-$ ")
            .replace("−", "$-$").replace(">=", r"$\geq$"))


LATEX_COLUMNS = [("success", "success"), ("collision", "collision"),
                 ("clear_1m", r"$\geq$1\,m clear"), ("min_person_m", "person dist. (m)"),
                 ("within_10", r"within 1\,m"), ("length_vs_classic", "length / classic"),
                 ("regret_pct", "regret")]


def _tex_fmt(value, metric: str) -> str:
    """A Table 4 figure for LaTeX (``_fmt``'s digits): a true minus sign, ``0.0`` never
    ``-0.0``, ``--`` for none."""
    digits = 2 if metric.endswith("_m") or "length" in metric else 1
    return tex_number(value, digits=digits)


def latex_twins(sub: pd.DataFrame, cols=LATEX_COLUMNS) -> list[str]:
    """The maps of one source and subset whose every LaTeX figure (value and interval)
    equals the classic map's: folded into its row."""
    def figures(m):
        return [_get(sub, map=m, metric=k) for k, _ in cols]

    classic = figures(CLASSIC)
    return [m for m in dict.fromkeys(sub[sub["metric"] == "success"]["map"])
            if m != CLASSIC and all(same_figures(a, b) for a, b in zip(figures(m), classic))]


def _tex_head(text: str) -> str:
    return r"\begin{tabular}[b]{@{}c@{}}" + text + r"\end{tabular}"


def to_latex(df: pd.DataFrame, standalone: bool = True) -> str:
    """Table 4 as LaTeX (booktabs): one ``table*`` per source and subset with the figures
    per map (values, intervals under them in ``\\scriptsize``), true minus signs, a
    ``\\label`` (``tab:navigation-<test|drives>-<all|passing>``) and a caption defining every
    figure. Maps whose every figure equals the classic map's (:func:`latex_twins`) share its
    row, marked ``classic$^{*}$`` and named in the caption. ``standalone``: a whole
    document, else the floats only (``--fragment``, to ``\\input``)."""
    body = []
    cols = LATEX_COLUMNS
    heads = {"clear_1m": r"$\geq$1\,m\\clear", "min_person_m": r"person\\dist.\ (m)",
             "within_10": r"within\\1\,m", "length_vs_classic": r"length /\\classic"}
    for source in dict.fromkeys(df["source"]):
        for subset in SUBSETS:
            sub = df[(df["source"] == source) & (df["subset"] == subset)]
            if _get(sub, map=CLASSIC, metric="success") is None:
                continue
            problems = int(_get(sub, map=CLASSIC, metric="success")["problems"])
            frames = int(sub["frames"].iloc[0])
            label = f"tab:navigation-{'test' if source == TEST else 'drives'}-{subset}"
            what = ("all problems" if subset == "all"
                    else rf"problems passing within {PASS_WITHIN_M:g}\,m of a person")
            twins = latex_twins(sub)
            caption = (
                rf"Navigation over the costmaps, {_tex(source)}, {what} ({problems} problems, "
                rf"{frames} frames). Paths planned on each map with Nav2 Smac Planner 2D's "
                r"cost and scored on the ground truth: success, share (\%) of problems whose "
                r"path has no cell inscribed or lethal in the truth; collision, share (\%) "
                r"with a path cell on a true obstacle; $\geq$1\,m clear, share (\%) of "
                r"problems whose path keeps $\geq$1\,m from every true person; person dist., "
                r"the minimum distance (m) from the path to a true person, mean over the "
                r"paths found; within 1\,m, share (\%) of path length within 1\,m of a "
                r"person; length / classic, path length over the classic map's path for the "
                r"same problem; regret, ground-truth cost over the truth map's own path (\%). "
                r"Below each value, its 95\,\% bootstrap interval over frames.")
            if twins:
                caption += (r" $^{*}$classic = " + ", ".join(_tex(m) for m in twins)
                            + r": every figure of these maps equals the classic map's, so "
                            r"they share its row.")
            body.append(r"\begin{table*}[t]\centering\small")
            body.append(rf"\caption{{{caption}}}")
            body.append(rf"\label{{{label}}}")
            body.append(r"\setlength{\tabcolsep}{4pt}")
            body.append(r"\begin{tabular}{@{}l" + "c" * len(cols) + "@{}}")
            body.append(r"\toprule")
            body.append(" & ".join(["map", *(_tex_head(heads[k]) if k in heads else h
                                             for k, h in cols)]) + r" \\")
            body.append(r"\midrule")
            for m in dict.fromkeys(sub[sub["metric"] == "success"]["map"]):
                if m in twins:
                    continue
                vals, ints = [], []
                for k, _ in cols:
                    r = _get(sub, map=m, metric=k)
                    vals.append(_tex_fmt(r["value"], k) if r is not None else "--")
                    ints.append(f"[{_tex_fmt(r['lo'], k)}, {_tex_fmt(r['hi'], k)}]"
                                if r is not None and math.isfinite(r["lo"]) else "")
                name = _tex(m) + (r"$^{*}$" if m == CLASSIC and twins else "")
                body.append(" & ".join([name, *vals]) + r" \\")
                if any(ints):
                    body.append(" & ".join(["", *(rf"{{\scriptsize {i}}}" for i in ints)])
                                + r" \\")
            body.append(r"\bottomrule")
            body.append(r"\end{tabular}")
            body.append(r"\end{table*}")
    floats = "\n".join(body) + "\n"
    return latex_document(floats) if standalone else floats


def table4_outputs(tex_path: str | os.PathLike) -> list[Path]:
    """The files written beside Table 4's LaTeX file: Markdown, CSV, the problems' CSV and
    the example figure; NavigationTableError when one of them would be the LaTeX file
    itself (checked before the evaluation)."""
    tex = Path(tex_path)
    try:
        md, csv = beside(tex, ".md", ".csv")
    except ValueError as e:
        raise NavigationTableError(str(e)) from None
    others = [tex.with_name(f"{tex.stem}_problems.csv"), tex.with_name(f"{tex.stem}_example.png")]
    if tex in others:
        raise NavigationTableError(f"--out {tex}: the name of a file written beside it; give "
                                   f"the table another name, e.g. {tex.with_suffix('.tex').name}")
    return [md, csv, *others]


def write_table4(df: pd.DataFrame, records: pd.DataFrame, tex_path: str | os.PathLike,
                 standalone: bool = True) -> dict[str, Path]:
    """Table 4 as LaTeX at ``tex_path``, Markdown and CSV (the long table) beside it, and the
    per-problem records as ``<stem>_problems.csv`` (each written atomically)."""
    tex = Path(tex_path)
    md, csv, problems, _ = table4_outputs(tex)
    write_text(problems, records.to_csv(index=False))
    write_text(csv, df.to_csv(index=False))
    lengths = scenario_lengths(records)
    text = to_markdown(df)
    if not lengths.empty:
        text += ("\nMean path length (m) per scenario, over the drive problems every map "
                 "solved:\n\n" + _md(["scenario", "map", "length m", "problems"],
                                     [[r.scenario, r.map, f"{r.length_m:.2f}", str(r.problems)]
                                      for r in lengths.itertuples()]) + "\n")
    write_text(md, text)
    write_text(tex, to_latex(df, standalone))
    return {"tex": tex, "md": md, "csv": csv, "problems": problems}


def log_table4(run, df: pd.DataFrame, figure: Path | None = None) -> None:
    """Log Table 4 (and the passing figure) into a wandb run."""
    import wandb

    def cell(v):
        if isinstance(v, float) and math.isnan(v):
            return None
        return v.item() if hasattr(v, "item") else v

    data = [[cell(v) for v in row] for row in df.itertuples(index=False)]
    payload = {"table4": wandb.Table(columns=[str(c) for c in df.columns], data=data)}
    if figure is not None and Path(figure).is_file():
        payload["navigation_example"] = wandb.Image(str(figure))
    run.log(payload)
    run.summary["table4_note"] = NOTE


# ---------------------------------------------------------------------------- the sweep

def check_drives(drives: list[Path]) -> None:
    """Refuse, before any work, a drive without people: Table 4's person figures need them."""
    for raw in drives:
        seq = read_sequence(raw)
        if not seq.people:
            raise NavigationTableError(
                f"{seq.raw}: the drive has no people, so Table 4's person figures have nothing "
                "to measure; render a scenario drive (tools/render_dataset.py --sequence "
                "--scenario crossing,...)")


def evaluate_navigation(sweep: str | os.PathLike, *, params=None, planner: PlannerParams =
                        DEFAULT_PARAMS, datasets=None, drive=None,
                        score_thresh: float | None = None, resolution: float = RESOLUTION_M,
                        max_frames: int | None = None, drive_runs: Iterable[str] | None = None,
                        goals: int = GOALS_PER_FRAME, goal_range=GOAL_RANGE_M, seed: int = 0,
                        figure_run: str | None = None, test: bool = True
                        ) -> NavigationScorer:
    """Plan and score every problem of a sweep (:func:`sweep_passes`); the scorer holds the
    records (``.frame()`` is Table 4, ``.example`` the figure's problem)."""
    scorer = NavigationScorer(planner, goals, tuple(goal_range), seed, figure_run)
    if drive is not None:
        check_drives(drive_folders(drive))
    sweep_passes(sweep, [scorer], params=params, datasets=datasets, drive=drive,
                 score_thresh=score_thresh, resolution=resolution, max_frames=max_frames,
                 drive_runs=drive_runs, test=test)
    return scorer
