"""Learning curves from detectron2-format metrics.json files: points, minutes, CSV, errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from inprocess import run_tool

TOOL = "tools/plot_curves.py"
RUNS = [f"{g}_{v}" for g in ("individual", "type", "safety") for v in ("plain", "aug")]
HEADS, ALL = 40, 60  # iterations per stage
STEP_S = {"heads": 0.6, "all": 1.2}  # detectron2 "time" per iteration (s)


def metrics_line(it: int, loss: float, time_s: float | None = None, **extra) -> str:
    row = {"iteration": it, "total_loss": loss, "loss_cls": loss / 3, "lr": 0.02,
           "data_time": 0.01, "eta_seconds": 10.0, **extra}
    if time_s is not None:
        row["time"] = time_s
    return json.dumps(row)


def write_run(run: Path, k: int, final_ap50: float | None = 30.0, evals=True) -> None:
    """One run as training leaves it: metrics every 20 iterations, an evaluation per stage."""
    for stage, n in (("heads", HEADS), ("all", ALL)):
        d = run / stage
        d.mkdir(parents=True)
        lines = [metrics_line(it, 3.0 - 0.01 * it - 0.1 * k, STEP_S[stage])
                 for it in range(19, n, 20)]
        (d / "metrics.json").write_text("\n".join(lines) + "\n")
        if evals:
            ev = {"iteration": n // 2 - 1, "global_iter": n // 2 + (HEADS if stage == "all" else 0),
                  "bbox/AP50": 5.0 * k + (1 if stage == "heads" else 10), "segm/AP50": 1.0}
            (d / "evaluations.json").write_text(json.dumps(ev) + "\n")
    if final_ap50 is not None:
        (run / "results.json").write_text(json.dumps({
            "run": run.name, "bbox": {"AP50": final_ap50 + k},
            "iterations": {"heads": HEADS, "all": ALL}}))


@pytest.fixture()
def sweep(tmp_path):
    root = tmp_path / "sweepA"
    for k, name in enumerate(RUNS):
        write_run(root / name, k)
    return root


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_cli_writes_plot_and_csv_with_the_right_points(sweep, tmp_path):
    out = tmp_path / "plots" / "curves.png"
    r = run_tool(TOOL, "--sweep", sweep, "--out", out)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = read_csv(out.with_suffix(".csv"))
    assert [r["run"] for r in rows if r["metric"] == "bbox_AP50" and r["stage"] == "final"] == RUNS

    safety = [r for r in rows if r["run"] == "safety_plain"]  # k = 4
    loss = [(r["stage"], int(r["iteration"]), float(r["value"]), float(r["wall_minutes"]))
            for r in safety if r["metric"] == "total_loss"]
    # Iterations done over both stages; minutes = sum of per-iteration times so far.
    assert loss == [
        ("heads", 20, pytest.approx(3.0 - 0.19 - 0.4), pytest.approx(20 * 0.6 / 60)),
        ("heads", 40, pytest.approx(3.0 - 0.39 - 0.4), pytest.approx(40 * 0.6 / 60)),
        ("all", 60, pytest.approx(3.0 - 0.19 - 0.4), pytest.approx((24 + 20 * 1.2) / 60)),
        ("all", 80, pytest.approx(3.0 - 0.39 - 0.4), pytest.approx((24 + 40 * 1.2) / 60)),
        ("all", 100, pytest.approx(3.0 - 0.59 - 0.4), pytest.approx((24 + 60 * 1.2) / 60)),
    ]
    ap = [(r["stage"], int(r["iteration"]), float(r["value"]), float(r["wall_minutes"]))
          for r in safety if r["metric"] == "bbox_AP50"]
    assert ap == [("heads", 20, 21.0, pytest.approx(12 / 60)),
                  ("all", 70, 30.0, pytest.approx((24 + 30 * 1.2) / 60)),
                  ("final", 100, 34.0, pytest.approx(96 / 60))]
    # One thread per run by default: CPU minutes = wall minutes.
    assert all(r["cpu_minutes"] == r["wall_minutes"] for r in rows)


def test_figure_axes_and_threads(sweep):
    import matplotlib.pyplot as plt

    from riskmap.experiments.curves import collect_curves, curve_rows, curves_figure

    curves = collect_curves(sweep)
    fig = curves_figure(curves, threads_per_run=2)
    try:
        ax_loss, ax_ap = fig.axes[:2]
        assert [ln.get_label() for ln in ax_loss.lines if not ln.get_label().startswith("_")] \
            == RUNS
        tops = list(ax_loss.child_axes)
        assert len(tops) == 1 and "CPU minutes" in tops[0].get_xlabel()
        assert "x 2 threads" in tops[0].get_xlabel()
        # The top axis maps the last iteration to the runs' CPU minutes (wall x 2 threads).
        ax_loss.set_xlim(0, 100)
        fig.canvas.draw()
        assert tops[0].get_xlim() == pytest.approx((0, 2 * 96 / 60))
        assert "AP50" in ax_ap.get_ylabel() and "total_loss" in ax_loss.get_ylabel()
    finally:
        plt.close(fig)
    rows = curve_rows(curves, threads_per_run=2)
    assert all(r["cpu_minutes"] == pytest.approx(2 * r["wall_minutes"]) for r in rows)


def test_resumed_stage_truncated_line_and_eval_in_metrics(tmp_path):
    from riskmap.experiments.curves import run_curves

    run = tmp_path / "s" / "safety_plain"
    (run / "heads").mkdir(parents=True)
    # Killed after iteration 39, resumed from the checkpoint at 19: 39 is logged again (the
    # later line wins), an evaluation put by detectron2's EvalHook sits in metrics.json, and
    # the last line was cut off by a second kill.
    (run / "heads" / "metrics.json").write_text("\n".join([
        metrics_line(19, 2.0, 0.5), metrics_line(39, 9.9, 5.0),
        metrics_line(39, 1.5, 0.5), json.dumps({"iteration": 49, "bbox/AP50": 12.5}),
        metrics_line(59, 1.0, 0.5), '{"iteration": 79, "total_lo']) + "\n")
    c = run_curves(run)
    assert [(p[1], p[2]) for p in c.loss] == [(20, 2.0), (40, 1.5), (60, 1.0)]
    assert [(p[1], p[2], p[3]) for p in c.ap50] == [(50, 12.5, pytest.approx(25 / 60))]
    assert c.final_ap50 is None and c.stage_ends == {"heads": 60}


def test_bad_input_exits_2_without_output(tmp_path, sweep):
    out = tmp_path / "o.png"
    r = run_tool(TOOL, "--sweep", tmp_path / "nope", "--out", out)
    assert r.returncode == 2 and "sweep folder" in r.stderr and "nope" in r.stderr
    assert "Traceback" not in r.stderr

    empty = tmp_path / "empty"
    (empty / "safety_plain").mkdir(parents=True)
    r = run_tool(TOOL, "--sweep", empty, "--out", out)
    assert r.returncode == 2 and "no run folder" in r.stderr

    bad = sweep / "type_aug" / "all" / "metrics.json"
    bad.write_text("{not json\n" + bad.read_text())
    r = run_tool(TOOL, sweep, "--out", out)  # the folder as an argument, as its siblings take
    assert r.returncode == 2 and "type_aug/all/metrics.json, line 1" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists() and not out.with_suffix(".csv").exists()
    r = run_tool(TOOL, sweep, "--sweep", sweep, "--out", out)
    assert r.returncode == 2 and "give the sweep folder once" in r.stderr


def test_log_curves_to_an_offline_wandb_run(sweep, tmp_path, monkeypatch):
    import wandb

    from riskmap.experiments.curves import log_curves, write_curves

    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    out = write_curves(sweep, tmp_path / "c.png")
    run = wandb.init(project="riskmap-test", dir=str(tmp_path), mode="offline",
                     reinit="create_new", name="summary")
    try:
        log_curves(run, out["png"], out["csv"])
        files = Path(run.dir)
    finally:
        run.finish()
    assert list(files.glob("media/images/curves_*.png"))
    tables = list(files.glob("media/table/curves_points*.table.json"))
    assert len(tables) == 1
    table = json.loads(tables[0].read_text())
    assert table["columns"] == ["run", "stage", "iteration", "metric", "value", "wall_minutes",
                                "cpu_minutes"]
    assert len(table["data"]) == out["points"]
