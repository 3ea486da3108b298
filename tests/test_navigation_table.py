"""Table 4: paths planned over costmaps and scored on the ground truth; the planted person
that the semantic map's keep-out radius makes a planner pass at a distance; the statistics."""

import math

import numpy as np
import pandas as pd
import pytest
from inprocess import run_tool

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParams
from riskmap.experiments.navigation_table import (
    CLASSIC,
    GROUND_TRUTH,
    NavigationScorer,
    NavigationTableError,
    table4_frame,
    to_latex,
    to_markdown,
)
from riskmap.navigation.planner import GridPlanner, PlannerParamError, PlannerParams
from riskmap.navigation.scoring import TruthScene, score_path

RES = 0.05


def corridor_with_person(person_y: float, half_width: float = 1.5):
    """A 12 m corridor along x (static walls at y = ±``half_width`` m) with one person (a
    0.5 m disc of human cells) standing at x = 6 m, y = ``person_y``; grid and masks."""
    grid = GridSpec(int(12 / RES), int(5 / RES), RES, 0.0, -2.5)
    xs, ys = grid.cell_centres()
    walls = np.zeros(grid.shape, bool)
    walls[np.abs(np.abs(ys) - half_width) < RES / 2 + 1e-9, :] = True
    person = (xs[None, :] - 6.0) ** 2 + (ys[:, None] - person_y) ** 2 <= 0.25 ** 2
    obs = ObstacleGrid.empty(grid)
    obs.add_mask("static", walls)
    obs.add_mask("human", person)
    return grid, obs, walls, person


def test_a_planted_person_is_passed_at_the_keepout_radius_on_the_semantic_map_only():
    params = CostmapParams()
    keepout = params.classes["human"].keepout_radius
    assert keepout == 1.0
    # the person stands 0.6 m off the corridor's middle: 1.85 m of floor on its other side
    grid, obs, walls, person = corridor_with_person(0.6)
    semantic, classic = semantic_costmap(obs, params), classic_costmap(obs, params)
    truth = TruthScene(semantic, obs.bits != 0, person, walls, RES)
    start, goal = grid.world_to_cell(0.5, 0.0), grid.world_to_cell(11.5, 0.0)
    score = {}
    for name, costs in (("semantic", semantic), ("classic", classic)):
        score[name] = score_path(GridPlanner(costs, RES).plan_one(start, goal), truth)
        assert score[name].found and not score[name].collision, name
    # the semantic map makes 1 m around the person inscribed: never entered; the static
    # margin (0.5 m) lets the path hug the wall instead
    assert score["semantic"].success and score["semantic"].min_person_m > keepout
    assert score["semantic"].min_static_m < 0.6
    # the classic map's one 1.0 m margin round person and wall alike is a cost the planner
    # splits down the middle of the gap: closer to the person, inside its true keep-out
    assert score["classic"].min_person_m < keepout and not score["classic"].success


def test_a_path_scored_on_another_truth_counts_its_collision():
    grid, obs, walls, person = corridor_with_person(0.0)
    empty = np.zeros(grid.shape, np.uint8)
    path = GridPlanner(empty, RES).plan_one(grid.world_to_cell(0.5, 0.0),
                                            grid.world_to_cell(11.5, 0.0))
    truth_costs = semantic_costmap(obs, CostmapParams())
    s = score_path(path, TruthScene(truth_costs, obs.bits != 0, person, walls, RES))
    assert s.found and s.collision and not s.success and s.min_person_m == 0.0


def records(maps, units=6, seed=0, gt_dist=1.5, classic_dist=0.5, model_dist=1.2):
    """Synthetic per-problem records: the truth keeps gt_dist, classic classic_dist, the
    model model_dist from people (plus noise), every path found and safe."""
    rng = np.random.default_rng(seed)
    rows = []
    dist = {CLASSIC: classic_dist, GROUND_TRUTH: gt_dist, "safety_plain": model_dist}
    for u in range(units):
        for g in range(3):
            noise = rng.normal(0, 0.05)
            for m in maps:
                d = dist[m] + noise
                rows.append({"source": "test frames", "unit": f"f{u}", "scenario": "",
                             "goal": g, "passing": g < 2, "map": m, "found": True,
                             "success": True, "collision": False, "min_person_m": d,
                             "length_m": 6.0, "within_05_m": 0.0, "within_10_m":
                             max(0.0, 1.0 - d) * 4, "min_static_m": 0.8, "truth_cost": 7.0,
                             "length_ratio": 1.0, "length_vs_classic": 1.0,
                             "regret_pct": 0.0, "plan_ms": 5.0})
    return pd.DataFrame(rows)


def test_table4_statistics_pair_the_maps_and_measure_the_gain_against_the_truth():
    maps = [CLASSIC, "safety_plain", GROUND_TRUTH]
    df = table4_frame(records(maps), resamples=200, seed=0)
    pick = lambda **k: df[np.logical_and.reduce([df[c] == v for c, v in k.items()])].iloc[0]
    gain = pick(subset="passing", map="safety_plain", metric="person_gain")
    assert gain["value"] == pytest.approx(100 * (1.2 - 0.5) / (1.5 - 0.5))
    diff = pick(subset="all", map="safety_plain - classic", metric="min_person_m_diff")
    assert diff["value"] == pytest.approx(0.7) and 0 < diff["lo"] <= 0.7 <= diff["hi"]
    # the shared noise cancels in the paired difference: its interval is tight
    assert diff["hi"] - diff["lo"] < 1e-6
    clear = pick(subset="all", map=GROUND_TRUTH, metric="clear_1m")
    assert clear["value"] == 100.0
    assert pick(subset="all", map=CLASSIC, metric="clear_1m")["value"] == 0.0
    md, tex = to_markdown(df), to_latex(df)
    assert "Table 4, test frames" in md and "safety_plain − classic" not in md
    assert "safety_plain - classic" in md and "person" in md
    assert r"\label{tab:navigation-test-passing}" in tex and "−" not in tex


def test_bad_settings_are_refused_naming_the_key():
    with pytest.raises(NavigationTableError, match="goal-range"):
        NavigationScorer(goal_range=(4.0, 12.0))
    with pytest.raises(NavigationTableError, match="goal-range"):
        NavigationScorer(goal_range=(5.0, 4.0))
    with pytest.raises(PlannerParamError, match="cost_travel_multiplier"):
        NavigationScorer(PlannerParams(cost_travel_multiplier=math.nan))
    with pytest.raises(NavigationTableError, match="goals"):
        NavigationScorer(goals_per_frame=0)


# ---------------------------------------------------------------------------- a real sweep

def test_operating_points_are_chosen_on_validation_and_used_by_the_predictor(tiny_sweep):
    import json

    from riskmap.engine.operating_points import read_operating_points
    from riskmap.engine.predictor import RunPredictor

    sweep, datasets = tiny_sweep
    run = sweep / "safety_plain"
    r = run_tool("tools/choose_operating_points.py", sweep, "--datasets", datasets)
    assert r.returncode == 0, r.stderr
    assert "safety_plain: static >=" in r.stdout and "2 validation images" in r.stdout
    data = json.loads((run / "operating_points.json").read_text())
    assert data["split"] == "val" and data["images"] == 2
    assert data["costs"]["human"] == {"miss": 5.0, "false": 1.0}
    points = read_operating_points(run)
    assert set(points.thresholds) == {"static", "dynamic", "human"}
    assert all(0.05 <= t <= 0.95 for t in points.thresholds.values())
    assert (run / "operating_points.png").is_file()  # a safety run: the figure
    predictor = RunPredictor.for_costmap(run)
    assert predictor.operating_points.thresholds == points.thresholds
    assert predictor.cfg.MODEL.ROI_HEADS.SCORE_THRESH_TEST == points.lowest
    # --score-thresh overrides the stored points for every class
    assert RunPredictor.for_costmap(run, 0.7).operating_points.threshold("human") == 0.7


def test_the_asymmetric_cost_keeps_low_scoring_people():
    from riskmap.experiments.operating_points import choose_class

    # ten true people; detections at scores 0.1 .. 0.9, every second one right
    scores = np.linspace(0.1, 0.9, 9)
    hits = np.array([i % 2 == 0 for i in range(9)])
    even = choose_class(scores, hits, 10, (1.0, 1.0))
    person = choose_class(scores, hits, 10, (5.0, 1.0))
    assert person.chosen < even.chosen  # a miss costs 5 false alarms: keep the doubtful ones
    assert person.chosen == pytest.approx(0.1)
    assert choose_class(scores, hits, 0, (5.0, 1.0)).chosen == 0.5  # no instance: default


def test_eval_navigation_on_a_trained_sweep_writes_table4(tiny_sweep, tmp_path):
    sweep, datasets = tiny_sweep
    out = tmp_path / "t4" / "table4.tex"
    r = run_tool("tools/eval_navigation.py", sweep, "--datasets", datasets, "--out", out,
                 "--bootstrap", "50", "--goals", "4", "--quiet")
    assert r.returncode == 0, r.stderr
    for name in ("table4.tex", "table4.md", "table4.csv", "table4_problems.csv"):
        assert (out.parent / name).is_file(), name
    problems = pd.read_csv(out.parent / "table4_problems.csv")
    assert set(problems["map"]) == {CLASSIC, "safety_plain", GROUND_TRUTH}
    truth = problems[problems["map"] == GROUND_TRUTH]
    assert len(truth) > 0 and truth["found"].all() and truth["success"].all()
    assert not problems["collision"].any()
    df = pd.read_csv(out.parent / "table4.csv")
    row = df[(df["map"] == GROUND_TRUTH) & (df["metric"] == "success") & (df["subset"] == "all")]
    assert float(row["value"].iloc[0]) == 100.0


@pytest.mark.parametrize("args,message", [
    (["--goal-range", "4,12"], "goal-range 4,12: goals farther than 10 m"),
    (["--goal-range", "x"], "goal-range 'x'"),
    (["--planner", "cost_travel_multiplier=-1"], "cost_travel_multiplier"),
    (["--planner", "cost_travel_multiplier=.nan"], "cost_travel_multiplier"),
    (["--planner", "allow_unknown=maybe"], "allow_unknown"),
    (["--planner", "speed=1"], "speed"),
    (["--goals", "0"], "goals 0"),
])
def test_eval_navigation_refuses_bad_settings_writing_nothing(tiny_sweep, tmp_path, args,
                                                             message):
    sweep, datasets = tiny_sweep
    out = tmp_path / "t4" / "table4.tex"
    r = run_tool("tools/eval_navigation.py", sweep, "--datasets", datasets, "--out", out, *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert r.stderr.count("error:") == 1 and "Traceback" not in r.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_a_drive_without_people_is_refused_before_any_work(tiny_sweep, scenario_drives,
                                                           tmp_path):
    import json
    import shutil

    sweep, datasets = tiny_sweep
    empty = tmp_path / "empty" / "layout_0000"
    shutil.copytree(scenario_drives / "layout_0000", empty)
    scene = json.loads((empty / "scene.json").read_text())
    scene["people"] = {}
    (empty / "scene.json").write_text(json.dumps(scene))
    out = tmp_path / "t4" / "table4.tex"
    r = run_tool("tools/eval_navigation.py", sweep, "--datasets", datasets, "--out", out,
                 "--drive", empty)
    assert r.returncode == 2 and "the drive has no people" in r.stderr, r.stderr
    assert r.stderr.count("error:") == 1 and not out.parent.exists()


def test_eval_navigation_prints_the_main_columns_and_all_with_verbose(tiny_sweep, tmp_path):
    sweep, datasets = tiny_sweep
    out = tmp_path / "t4" / "table4.tex"
    args = (sweep, "--datasets", datasets, "--out", out, "--bootstrap", "20", "--goals", "4")
    r = run_tool("tools/eval_navigation.py", *args)
    assert r.returncode == 0, r.stderr
    md = (out.parent / "table4.md").read_text()
    lines = r.stdout.splitlines()
    assert lines[0].startswith("Table 4, test frames") and len(lines) < len(md.splitlines())
    head = next(line for line in lines if line.startswith("| map |"))
    assert "success %" in head and "plan ms" not in head and "plan ms" in md
    assert "Paired differences" not in r.stdout and str(out.parent / "table4.md") in lines[-1]
    r = run_tool("tools/eval_navigation.py", *args, "--verbose")  # plan ms differ: reread
    assert r.returncode == 0 and r.stdout.strip() == (out.parent / "table4.md").read_text().strip()
