#!/usr/bin/env python
"""A sweep of bad inputs against every CLI, each case a real process, classified automatically.

    .venv/bin/python tests/fault_sweep.py                    # every case, 2 at a time
    .venv/bin/python tests/fault_sweep.py --only costmap_    # the cases whose name holds it
    .venv/bin/python tests/fault_sweep.py --out /tmp/sweep   # keep the fixtures and cases

Not collected by pytest (no ``test_`` prefix): it takes about 20 minutes on 2 cores. The cases
are not those of tests/test_bad_input.py, test_property_inputs.py, test_run_safety.py or
test_interrupted_writers.py. The fixtures (a tiny raw dataset and its COCO build, a tiny
trained run, frames, a sequence, photos) are made at the start, in a few minutes; each case
then runs ``python <tool> ...`` in a fresh folder of its own, with a timeout.

Each outcome is one of (the contract of docs/guarantees.md):

- clean: a refused input ends in one ``error:`` line naming the file or option (argparse may
  print its usage first), exit 2, no traceback, and the case's folder as it was; a valid but
  odd input ends in exit 0 with a correct result;
- traceback: "Traceback (most recent call last)", an uncaught exception's last line, or a
  Python exception's name in the error line;
- nonsense accepted: exit 0 on input that must be refused, or a wrong result;
- left behind: a refused case that created or changed files or folders;
- unclear error: refused, but not with one ``error:`` line naming the file or option, or not
  with exit 2;
- wrongly refused: valid input refused;
- hang: the case ran past its timeout;
- abort: the interpreter crashed (a signal, "Fatal Python error").
"""

from __future__ import annotations

import argparse
import builtins
import contextlib
import fnmatch
import json
import math
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter, defaultdict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import yaml
from inprocess import REPO, run_python, start_python
from PIL import Image
from scenes import write_frame, write_sequence

from riskmap.costmap.io.nav2 import write_nav2_params
from riskmap.costmap.params import CostmapParams
from riskmap.data.coco_builder import build_coco
from riskmap.data.exr import write_exr
from riskmap.data.synthetic import write_raw_dataset
from riskmap.engine.operating_points import OperatingPoints, write_operating_points

OUTCOMES = ("clean", "traceback", "nonsense accepted", "left behind", "unclear error",
            "wrongly refused", "hang", "abort")
TIMEOUT_S = 120.0
# An uncaught exception's last line ("ValueError: ...", "json.decoder.JSONDecodeError: ...").
UNCAUGHT = re.compile(r"^(?:[A-Za-z_][\w.]*\.)?[A-Z]\w*(?:Error|Exception|Exit)(?::|$)", re.M)
PY_EXCEPTIONS = {n for n, v in vars(builtins).items()
                 if isinstance(v, type) and issubclass(v, BaseException)
                 and not issubclass(v, Warning)} | {"JSONDecodeError", "YAMLError",
                                                      "UnpicklingError", "ScannerError",
                                                      "ParserError", "ConstructorError"}
# The one error line; argparse's own starts with the program's name ("costmap.py: error: ...").
ERROR_LINE = re.compile(r"^(?:[\w.-]+: )?error: ")
NAMED_EXCEPTION = re.compile(r"\b(" + "|".join(sorted(PY_EXCEPTIONS)) + r")\b")


# ---------------------------------------------------------------------------- cases

Setup = Callable[[Path, Path], None]  # (case folder, world folder)


@dataclass(frozen=True)
class Case:
    """One command. ``{w}`` in args is the shared fixture folder (never written), ``{c}`` the
    case's own folder (``setup`` fills it first). ``expect``: refuse (exit 2, one line naming
    ``names``), accept (exit 0 and ``check`` holds) or either."""

    name: str
    fault: str  # the class of fault
    args: tuple[str, ...]
    expect: str = "refuse"
    names: tuple[str, ...] = ()
    setup: tuple[Setup, ...] = ()
    check: Callable[[Path, subprocess.CompletedProcess], str | None] | None = None
    allow: tuple[str, ...] = ()  # glob patterns (relative to {c}) a refusal may leave
    env: dict = field(default_factory=dict)
    timeout: float = TIMEOUT_S
    round: int = 1  # 2, 3: written after the rounds before were fixed (cases no fix saw)

    @property
    def tool(self) -> str:
        return self.args[0]


CASES: list[Case] = []


def case(name, fault, *args, **kw) -> None:
    if any(c.name == name for c in CASES):
        raise ValueError(f"two cases named {name}")
    for key in ("setup", "names", "allow"):
        if key in kw and not isinstance(kw[key], tuple):
            kw[key] = tuple(kw[key]) if isinstance(kw[key], list) else (kw[key],)
    CASES.append(Case(name, fault, tuple(str(a) for a in args), **kw))


def option_cases(prefix: str, fault: str, base: tuple, rows, **kw) -> None:
    """A refused case ``<prefix>_<name>`` per row (name, extra arguments, what its error line
    names) of ``rows``, run as ``base`` + the extra arguments; a name holding nan or inf is
    of fault NaN/inf."""
    for nm, extra, named in rows:
        case(f"{prefix}_{nm}", "NaN/inf" if "nan" in nm or "inf" in nm else fault, *base,
             *extra, names=named, **kw)


# -- setup helpers: each returns a Setup

def _fresh(p: Path) -> Path:
    """``p`` ready to be written: its folder made, an old file (maybe a hard link to a
    fixture's) removed rather than written through."""
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.is_symlink() or p.is_file():
        p.unlink()
    return p


def put(rel: str, data: bytes | str) -> Setup:
    """Write ``data`` to ``{c}/rel``."""
    def run(c: Path, w: Path) -> None:
        p = _fresh(c / rel)
        p.write_bytes(data.encode() if isinstance(data, str) else data)
    return run


def put_json(rel: str, doc, **kw) -> Setup:
    return put(rel, json.dumps(doc, **kw))


def mkdir(rel: str) -> Setup:
    return lambda c, w: (c / rel).mkdir(parents=True, exist_ok=True)


def _copy_file(src, dst) -> None:
    # big files (weights, predictions) hard-linked: every writer of the project renames a
    # new file into place, so a link is never written through
    if os.path.getsize(src) > 1 << 20:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copy2(src, dst)


def copy(src: str, rel: str | None = None) -> Setup:
    """Copy ``{w}/src`` (a file or folder) to ``{c}/rel`` (default: the same path)."""
    def run(c: Path, w: Path) -> None:
        s, d = w / src, c / (rel or src)
        d.parent.mkdir(parents=True, exist_ok=True)
        if s.is_dir():
            shutil.copytree(s, d, copy_function=_copy_file, symlinks=True)
        else:
            _copy_file(s, d)
    return run


def remove(rel: str) -> Setup:
    def run(c: Path, w: Path) -> None:
        p = c / rel
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    return run


def symlink(rel: str, target: str) -> Setup:
    """``{c}/rel`` -> ``target`` (relative to the link's folder, or ``{c}``/``{w}``)."""
    def run(c: Path, w: Path) -> None:
        p = c / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_symlink() or p.exists():
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        os.symlink(target.format(c=c, w=w), p)
    return run


def edit_json(rel: str, fn: Callable[[object], object]) -> Setup:
    """``{c}/rel`` rewritten as ``fn(its document)`` (NaN/Infinity as Python writes them)."""
    def run(c: Path, w: Path) -> None:
        doc = json.loads((c / rel).read_text())
        _fresh(c / rel).write_text(json.dumps(fn(doc)))
    return run


def truncate(rel: str, keep: float = 0.5) -> Setup:
    def run(c: Path, w: Path) -> None:
        data = (c / rel).read_bytes()
        _fresh(c / rel).write_bytes(data[: int(len(data) * keep)])
    return run


def garbage(rel: str, n: int = 4096, seed: int = 0) -> Setup:
    return put(rel, np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes())


def npy(rel: str, array) -> Setup:
    def run(c: Path, w: Path) -> None:
        np.save(_fresh(c / rel), array, allow_pickle=True)
    return run


def exr(rel: str, channels: dict) -> Setup:
    def run(c: Path, w: Path) -> None:
        write_exr(_fresh(c / rel), channels)
    return run


def png(rel: str, array) -> Setup:
    def run(c: Path, w: Path) -> None:
        Image.fromarray(np.asarray(array)).save(_fresh(c / rel))
    return run


def bomb_png(rel: str, width: int, height: int) -> Setup:
    """A tiny PNG whose header claims ``width`` x ``height`` pixels (a decompression bomb)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2,
                                                                 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 1024)) + chunk(b"IEND", b""))
    return put(rel, data)


# -- result checks of accepted cases

def exists(*rels: str) -> Callable:
    def check(c: Path, proc) -> str | None:
        missing = [r for r in rels if not any(c.glob(r))]
        return f"missing outputs: {', '.join(missing)}" if missing else None
    return check


def mentions(*words: str, then: Callable | None = None) -> Callable:
    """An accepted case must say ``words`` on stderr (a skipped input named), and ``then``."""
    def check(c: Path, proc) -> str | None:
        missing = [w for w in words if w not in proc.stderr + proc.stdout]
        if missing:
            return f"does not mention {', '.join(missing)}"
        return then(c, proc) if then else None
    return check


# ---------------------------------------------------------------------------- fixtures

FRAME_STEM = "000000"


def build_world(w: Path) -> None:
    """The fixtures every case reads (the world folder is never written by a case)."""
    t0 = time.monotonic()
    raw = write_raw_dataset(w / "raw", 12, 96, 96, seed=0)  # with depth and cameras
    with contextlib.redirect_stdout(sys.stderr):
        build_coco(raw, w / "datasets" / "cpu_demo", split=(8, 2, 2), seed=0, workers=1,
                   progress=False)
    (w / "datasets" / "cpu_demo" / ".build_cache").exists() and shutil.rmtree(
        w / "datasets" / "cpu_demo" / ".build_cache")
    env = dict(base_env(w), WANDB_MODE="disabled")
    run = w / "sweep" / "safety_plain"
    proc = run_python("train_net.py", "--config-file",
                      REPO / "configs" / "cpu" / "safety_plain.yaml", "OUTPUT_DIR", run,
                      "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "0.0",
                      "RISKMAP.WANDB.ENABLED", "False", "DATALOADER.NUM_WORKERS", "0", env=env)
    if proc.returncode != 0:
        raise SystemExit(f"the tiny training failed:\n{proc.stderr[-4000:]}")
    for f in run.rglob("model_0*.pth"):
        f.unlink()
    write_operating_points(run, OperatingPoints({"human": 0.3, "dynamic": 0.4, "static": 0.5}))
    write_frame(w / "frame" / "layout_0000", FRAME_STEM)
    write_sequence(w / "seq" / "layout_0000")
    write_nav2_params(w / "nav2.yaml", CostmapParams())
    (w / "params.yaml").write_text(json.dumps(CostmapParams().to_dict()))  # JSON is YAML
    photos = w / "photos"
    photos.mkdir()
    shutil.copy(raw / "images" / "000000.png", photos / "a.png")
    shutil.copy(raw / "images" / "000001.png", photos / "b.png")
    print(f"fixtures made in {time.monotonic() - t0:.0f} s: {w}", file=sys.stderr)


def base_env(w: Path) -> dict:
    env = dict(os.environ)
    for k in ("WANDB_API_KEY", "WANDB_SERVICE", "SLURM_JOB_ID", "SLURM_ARRAY_TASK_ID"):
        env.pop(k, None)
    env.update(DETECTRON2_DATASETS=str(w / "datasets"), WANDB_MODE="disabled",
               FVCORE_CACHE=str(w.parent / "fvcore"), MPLCONFIGDIR=str(w.parent / "mpl"),
               PYTHONDONTWRITEBYTECODE="1")
    return env


# ---------------------------------------------------------------------------- running

def snapshot(root: Path) -> dict[str, tuple]:
    """path -> (kind, size, mtime) of everything under ``root`` (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            st = p.lstat()
            kind = "l" if p.is_symlink() else "d" if p.is_dir() else "f"
            out[str(p.relative_to(root))] = (kind, 0 if kind == "d" else st.st_size,
                                             0 if kind == "d" else st.st_mtime_ns)
    return out


@dataclass
class Result:
    case: Case
    outcome: str
    detail: str
    rc: int | None
    stderr: str
    seconds: float


def fill(text: str, c: Path, w: Path) -> str:
    return text.replace("{c}", str(c)).replace("{w}", str(w))


def run_case(case: Case, w: Path, root: Path) -> Result:
    c = root / case.name
    if c.exists():
        shutil.rmtree(c)
    c.mkdir(parents=True)
    for s in case.setup:
        s(c, w)
    before = snapshot(c)
    env = base_env(w)
    env.update({k: fill(v, c, w) for k, v in case.env.items()})
    env["WANDB_DIR"] = str(c)
    args = [fill(a, c, w) for a in case.args]
    t0 = time.monotonic()
    proc = start_python(*args, cwd=c, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                        text=True, errors="replace", start_new_session=True)
    timed_out = False
    try:
        out, err = proc.communicate(timeout=case.timeout)
    except subprocess.TimeoutExpired:
        timed_out = True
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    seconds = time.monotonic() - t0
    done = subprocess.CompletedProcess(args, proc.returncode, out, err)
    outcome, detail = classify(case, done, timed_out, before, snapshot(c), c)
    return Result(case, outcome, detail, proc.returncode, err, seconds)


def changes(before: dict, after: dict, allow: tuple[str, ...]) -> list[str]:
    found = [f"+{p}" for p in after if p not in before]
    found += [f"~{p}" for p in after if p in before and after[p] != before[p]]
    found += [f"-{p}" for p in before if p not in after]
    return sorted(f for f in found if not any(fnmatch.fnmatch(f[1:], a) for a in allow))


def classify(case: Case, proc, timed_out: bool, before: dict, after: dict, c: Path
             ) -> tuple[str, str]:
    err, out, rc = proc.stderr, proc.stdout, proc.returncode
    if "Fatal Python error" in err or (rc is not None and rc < 0 and not timed_out):
        return "abort", f"rc {rc}"
    if "Traceback (most recent call last)" in err + out or UNCAUGHT.search(err):
        m = UNCAUGHT.search(err)
        return "traceback", m.group(0) if m else "Traceback"
    if timed_out:
        return "hang", f"no exit within {case.timeout:g} s"
    errors = [line for line in err.splitlines() if ERROR_LINE.match(line)]
    named = NAMED_EXCEPTION.search(errors[0]) if len(errors) == 1 else None
    if named:
        return "traceback", f"exception name in the error line: {named.group(0)}"
    if rc == 0:
        if case.expect == "refuse":
            return "nonsense accepted", "exit 0"
        problem = case.check(c, proc) if case.check else None
        return ("nonsense accepted", problem) if problem else ("clean", "accepted")
    left = changes(before, after, case.allow)
    if left:
        return "left behind", ", ".join(left[:6]) + (" ..." if len(left) > 6 else "")
    if case.expect == "accept":
        return "wrongly refused", (errors or err.splitlines()[-1:] or ["(no output)"])[0]
    if rc != 2 or len(errors) != 1:
        return "unclear error", f"rc {rc}, {len(errors)} error lines"
    text = fill(errors[0], c, Path("/"))
    missing = [n for n in case.names if n not in text]
    if missing:
        return "unclear error", f"does not name {', '.join(missing)}"
    return "clean", "refused"


# ---------------------------------------------------------------------------- report

def report(results: list[Result]) -> str:
    lines = []
    total = len(results)
    tally = Counter(r.outcome for r in results)
    lines.append("outcome tally:")
    for o in OUTCOMES:
        if tally[o]:
            lines.append(f"  {o:18s} {tally[o]:4d}")
    for title, key in (("per tool", lambda r: r.case.tool), ("per fault", lambda r: r.case.fault)):
        groups: dict[str, Counter] = defaultdict(Counter)
        for r in results:
            groups[key(r)][r.outcome] += 1
        lines.append(f"{title} (clean/total, then what else):")
        for g in sorted(groups):
            cnt = groups[g]
            n = sum(cnt.values())
            rest = ", ".join(f"{o} {cnt[o]}" for o in OUTCOMES[1:] if cnt[o])
            lines.append(f"  {g:34s} {cnt['clean']:3d}/{n:<3d} {rest}")
    bad = [r for r in results if r.outcome != "clean"]
    if bad:
        lines.append("not clean:")
    for r in sorted(bad, key=lambda r: (r.outcome, r.case.name)):
        lines.append(f"- {r.case.name} [{r.case.tool}, {r.case.fault}] {r.outcome}: {r.detail}")
        tail = [t for t in r.stderr.strip().splitlines() if t.strip()][-4:]
        lines += [f"    | {t[:300]}" for t in tail]
    clean = tally["clean"]
    lines.append(f"clean: {clean}/{total} = {100.0 * clean / max(total, 1):.1f} %")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="run the cases whose name holds NAME (repeatable; a glob works too)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the fixtures and cases, kept (default: a temporary one, "
                        "removed); fixtures already there are reused")
    p.add_argument("--jobs", type=int, default=2, choices=(1, 2), help="cases at a time")
    p.add_argument("--round", type=int, default=None, choices=(1, 2, 3),
                   help="only the cases of this round (2, 3: written after the fixes of the "
                        "rounds before, to measure cases no fix has seen)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--json", type=Path, default=None, help="also write every outcome here")
    args = p.parse_args(argv)
    cases = [c for c in CASES if (not args.only or any(
        o in c.name or fnmatch.fnmatch(c.name, o) for o in args.only))
        and args.round in (None, c.round)]
    if args.list:
        for c in cases:
            print(f"{c.name:44s} {c.tool:32s} {c.fault:22s} {c.expect}")
        print(f"{len(cases)} cases")
        return 0
    if not cases:
        print(f"error: no case matches --only {' '.join(args.only)}", file=sys.stderr)
        return 2
    root = args.out or Path(tempfile.mkdtemp(prefix="fault_sweep_"))
    w = root / "world"
    if not (w / "done").is_file():
        shutil.rmtree(w, ignore_errors=True)
        w.mkdir(parents=True)
        build_world(w)
        (w / "done").write_text("")
    world_before = snapshot(w)
    t0 = time.monotonic()
    results: list[Result] = []
    with ThreadPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(run_case, c, w, root / "cases") for c in cases]
        for f in futures:
            r = f.result()
            results.append(r)
            print(f"[{len(results):3d}/{len(cases)}] {r.outcome:17s} {r.case.name} "
                  f"({r.seconds:.1f} s)", file=sys.stderr, flush=True)
    touched = changes(world_before, snapshot(w), ())
    print(report(results))
    if touched:
        print(f"warning: the cases changed the fixtures: {', '.join(touched[:10])}")
    print(f"{len(results)} cases in {time.monotonic() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps([{"case": r.case.name, "tool": r.case.tool,
                                          "fault": r.case.fault, "outcome": r.outcome,
                                          "detail": r.detail, "rc": r.rc,
                                          "stderr_tail": r.stderr[-2000:]} for r in results],
                                        indent=1))
    if args.out is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0 if all(r.outcome == "clean" for r in results) else 1


# ---------------------------------------------------------------------------- the cases
# Placeholders: {w} the fixtures, {c} the case's own folder (also its working folder).

RUN = "{w}/sweep/safety_plain"
GT_RAW = "{c}/raw"  # a copy of the fixtures' raw dataset, stem 000000

# -- tools/costmap.py: one frame from the ground truth
CM = "tools/costmap.py"
GT = (CM, "--ground-truth", GT_RAW, "--stem", FRAME_STEM, "--out", "{c}/cm")
RAW = (copy("raw"),)
DEPTH0 = f"raw/depth/{FRAME_STEM}.exr"
INDEX0 = f"raw/index/{FRAME_STEM}.exr"
CAM0 = f"raw/cameras/{FRAME_STEM}.json"
IMG0 = f"raw/images/{FRAME_STEM}.png"

case("costmap_gt_valid", "baseline", *GT, expect="accept", setup=RAW,
     check=exists("cm/000000_semantic.pgm", "cm/000000_classic_costs.npy"))
case("costmap_gt_stem_missing", "missing file", CM, "--ground-truth", GT_RAW, "--stem",
     "999999", "--out", "{c}/cm", setup=RAW, names="999999")
case("costmap_gt_raw_missing", "missing file", CM, "--ground-truth", "{c}/nope", "--stem",
     FRAME_STEM, "--out", "{c}/cm", names="nope")
case("costmap_gt_raw_is_file", "file for folder", CM, "--ground-truth", "{c}/f", "--stem",
     FRAME_STEM, "--out", "{c}/cm", setup=put("f", "x"), names="f")
case("costmap_gt_depth_empty", "empty file", *GT, setup=(*RAW, put(DEPTH0, b"")),
     names="depth/000000.exr")
case("costmap_gt_depth_garbage", "binary garbage", *GT, setup=(*RAW, garbage(DEPTH0)),
     names="depth/000000.exr")
case("costmap_gt_depth_truncated", "truncated file", *GT, setup=(*RAW, truncate(DEPTH0)),
     names="depth/000000.exr")
case("costmap_gt_depth_folder", "folder for file", *GT, setup=(*RAW, remove(DEPTH0),
                                                              mkdir(DEPTH0)),
     names="depth/000000.exr")
case("costmap_gt_index_missing", "missing file", *GT, setup=(*RAW, remove(INDEX0)),
     names="index/000000.exr")
case("costmap_gt_index_wrong_channel", "wrong content", *GT,
     setup=(*RAW, exr(INDEX0, {"R": np.zeros((96, 96), np.float32)})), names="index/000000.exr")
case("costmap_gt_index_wrong_size", "wrong size", *GT,
     setup=(*RAW, exr(INDEX0, {"index": np.zeros((40, 30), np.float32)})),
     names="index/000000.exr")
case("costmap_gt_index_fraction", "wrong content", *GT,
     setup=(*RAW, exr(INDEX0, {"index": np.full((96, 96), 1.5, np.float32)})),
     names="index/000000.exr")
case("costmap_gt_index_nan", "NaN/inf", *GT,
     setup=(*RAW, exr(INDEX0, {"index": np.full((96, 96), np.nan, np.float32)})),
     names="index/000000.exr")
case("costmap_gt_index_unknown_instance", "valid but odd", *GT, expect="either",
     setup=(*RAW, exr(INDEX0, {"index": np.full((96, 96), 999.0, np.float32)})),
     names="999")
case("costmap_gt_depth_all_inf", "NaN/inf", *GT,
     setup=(*RAW, exr(DEPTH0, {"depth": np.full((96, 96), np.inf, np.float32)})),
     names="depth")
case("costmap_gt_depth_int_channel", "wrong type", *GT, expect="either",
     setup=(*RAW, exr(DEPTH0, {"depth": np.full((96, 96), 3, np.uint32)})))
case("costmap_gt_camera_empty", "empty file", *GT, setup=(*RAW, put(CAM0, "")),
     names="cameras/000000.json")
case("costmap_gt_camera_garbage", "binary garbage", *GT, setup=(*RAW, garbage(CAM0)),
     names="cameras/000000.json")
case("costmap_gt_camera_latin1", "wrong encoding", *GT,
     setup=(*RAW, put(CAM0, '{"width": 96, "h\xe9ight": 96}'.encode("latin-1"))),
     names="cameras/000000.json")
case("costmap_gt_camera_utf8_bom", "wrong encoding", *GT, expect="either",
     setup=(*RAW, edit_json(CAM0, lambda d: d),
            lambda c, w: (c / CAM0).write_bytes(b"\xef\xbb\xbf" + (c / CAM0).read_bytes())),
     names="cameras/000000.json")
case("costmap_gt_camera_top_list", "mapping vs list", *GT,
     setup=(*RAW, edit_json(CAM0, lambda d: list(d.values()))), names="cameras/000000.json")
case("costmap_gt_camera_folder", "folder for file", *GT, setup=(*RAW, remove(CAM0), mkdir(CAM0)),
     names="cameras/000000.json")
case("costmap_gt_camera_symlink_loop", "symlink loop", *GT,
     setup=(*RAW, symlink(CAM0, "000000.json")), names="cameras/000000.json")
case("costmap_gt_scene_missing", "missing file", *GT, setup=(*RAW, remove("raw/scene.json")),
     names="scene.json")
case("costmap_gt_scene_truncated", "truncated file", *GT,
     setup=(*RAW, truncate("raw/scene.json", 0.6)), names="scene.json")
case("costmap_gt_scene_utf16", "wrong encoding", *GT, expect="either",
     setup=(*RAW, lambda c, w: (c / "raw/scene.json").write_bytes(
         (c / "raw/scene.json").read_text().encode("utf-16"))), names="scene.json")
case("costmap_gt_scene_null", "wrong type", *GT, setup=(*RAW, put("raw/scene.json", "null")),
     names="scene.json")
for opt, vals, nm in (("--resolution", ("0",), "resolution_zero"),
                      ("--resolution", ("-0.05",), "resolution_negative"),
                      ("--resolution", ("nan",), "resolution_nan"),
                      ("--resolution", ("inf",), "resolution_inf"),
                      ("--resolution", ("1e-7",), "resolution_tiny"),  # 10^15 cells
                      ("--origin", ("nan", "0"), "origin_nan"),
                      ("--origin", ("1e12", "0"), "origin_far"),
                      ("--robot", ("nan", "0", "0"), "robot_nan"),
                      ("--robot", ("0", "0", "inf"), "robot_yaw_inf"),
                      ("--robot", ("1e9", "0", "0"), "robot_far"),
                      ("--dt", ("0",), "dt_zero"), ("--dt", ("-1",), "dt_negative"),
                      ("--dt", ("nan",), "dt_nan"),
                      ("--human", ("nan", "0", "1", "0"), "human_nan"),
                      ("--human", ("0", "0", "1e9", "0"), "human_speed_huge"),
                      ("--size", ("5", "-5"), "size_negative"),
                      ("--size", ("-inf", "5"), "size_minus_inf")):
    case(f"costmap_gt_{nm}", "NaN/inf" if ("nan" in nm or "inf" in nm) else "bad number",
         *GT, opt, *vals, setup=RAW, names=opt.lstrip("-"))
case("costmap_gt_laser_missing", "missing file", *GT, "--laser", "{c}/nope.npy",
     setup=RAW, names="nope.npy")
case("costmap_gt_laser_garbage_npy", "binary garbage", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, garbage("l.npy")), names="l.npy")
case("costmap_gt_laser_text_csv", "wrong type", *GT, "--laser", "{c}/l.csv",
     setup=(*RAW, put("l.csv", "x,y\nleft,right\n")), names="l.csv")
case("costmap_gt_laser_3_columns", "wrong size", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, npy("l.npy", np.ones((4, 3)))), expect="either", names="l.npy")
case("costmap_gt_laser_1_column", "wrong size", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, npy("l.npy", np.ones((4, 1)))), names="l.npy")
case("costmap_gt_laser_nan", "NaN/inf", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, npy("l.npy", np.full((4, 2), np.nan))), expect="either", names="l.npy")
case("costmap_gt_laser_object_npy", "wrong type", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, npy("l.npy", np.array([{"x": 1}, None], dtype=object))), names="l.npy")
case("costmap_gt_laser_empty_csv", "empty file", *GT, "--laser", "{c}/l.csv",
     setup=(*RAW, put("l.csv", "")), expect="either", names="l.csv")
case("costmap_gt_laser_folder", "folder for file", *GT, "--laser", "{c}/l.npy",
     setup=(*RAW, mkdir("l.npy")), names="l.npy")
case("costmap_gt_prev_missing", "missing file", *GT, "--prev", "424242", setup=RAW,
     names="424242")
case("costmap_gt_name_unicode", "unicode name", *GT, "--name", "Kostenkarte_ü_日本",
     expect="accept", setup=RAW, check=exists("cm/Kostenkarte_ü_日本_semantic.pgm"))
case("costmap_gt_out_unicode_spaces", "unicode name", CM, "--ground-truth", GT_RAW, "--stem",
     FRAME_STEM, "--out", "{c}/Kar te ß", expect="accept", setup=RAW,
     check=exists("Kar te ß/000000_semantic.yaml"))
case("costmap_gt_duplicated_stem", "duplicated flag", CM, "--ground-truth", GT_RAW, "--stem",
     "999999", "--stem", FRAME_STEM, "--out", "{c}/cm", expect="either", setup=RAW,
     names="--stem")
case("costmap_gt_out_is_raw_images", "output inside input", CM, "--ground-truth", GT_RAW,
     "--stem", FRAME_STEM, "--out", "{c}/raw/images", expect="either", setup=RAW,
     names="--out")
case("costmap_gt_out_symlink_loop", "symlink loop", *GT[:-1], "{c}/loop/cm",
     setup=(*RAW, symlink("loop", "loop")), names="loop")
case("costmap_gt_out_is_file", "file for folder", *GT[:-1], "{c}/f",
     setup=(*RAW, put("f", "keep")), names="f")
case("costmap_gt_name_dot", "bad name", *GT, "--name", ".", setup=RAW, names="--name")
case("costmap_gt_name_too_long", "bad name", *GT, "--name", "n" * 300, setup=RAW,
     names="--name")
case("costmap_gt_name_nul", "bad name", *GT, "--name", "a\x01b", expect="either", setup=RAW,
     names="--name")

# -- --params files: the project's YAML and Nav2's
P = (*GT, "--params", "{c}/p.yaml")
case("costmap_params_folder", "folder for file", *GT, "--params", "{c}/pdir",
     setup=(*RAW, mkdir("pdir")), names="pdir")
case("costmap_params_empty", "empty file", *P, setup=(*RAW, put("p.yaml", "")),
     expect="either", names="p.yaml")
case("costmap_params_garbage", "binary garbage", *P, setup=(*RAW, garbage("p.yaml")),
     names="p.yaml")
case("costmap_params_top_list", "mapping vs list", *P,
     setup=(*RAW, put("p.yaml", "- inscribed_radius: 0.3\n")), names="p.yaml")
case("costmap_params_top_scalar", "wrong type", *P, setup=(*RAW, put("p.yaml", "0.3\n")),
     names="p.yaml")
case("costmap_params_latin1", "wrong encoding", *P,
     setup=(*RAW, put("p.yaml", "inscribed_radius: 0.3 # r\xe9glage\n".encode("latin-1"))),
     names="p.yaml")
case("costmap_params_symlink_loop", "symlink loop", *P, setup=(*RAW, symlink("p.yaml",
                                                                               "p.yaml")),
     names="p.yaml")
case("costmap_params_truncated", "truncated file", *P,
     setup=(*RAW, put("p.yaml", "classes:\n  human:\n    inflation_radius: [1.0,\n")),
     names="p.yaml")
case("costmap_params_tab_indent", "wrong content", *P,
     setup=(*RAW, put("p.yaml", "classes:\n\thuman:\n\t\tinflation_radius: 2\n")),
     names="p.yaml")
case("costmap_params_python_tag_nested", "code in data", *P,
     setup=(*RAW, put("p.yaml", "classes:\n  human:\n    inflation_radius: !!python/object/"
                                "apply:os.getcwd []\n")), names="p.yaml")
case("costmap_params_anchor_bomb", "huge size", *P,
     setup=(*RAW, put("p.yaml", "a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, "
                                "*a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n"
                                "d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
                                "e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\n"
                                "f: [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n")), names="p.yaml")
case("costmap_params_inflation_string", "number vs name", *P,
     setup=(*RAW, put("p.yaml", "classes:\n  human:\n    inflation_radius: wide\n")),
     names="p.yaml")
case("costmap_params_nan_yaml", "NaN/inf", *P,
     setup=(*RAW, put("p.yaml", "inscribed_radius: .nan\n")), names="p.yaml")
case("costmap_params_negative_scaling", "bad number", *P,
     setup=(*RAW, put("p.yaml", "classic:\n  cost_scaling_factor: -3\n")), names="p.yaml")
case("costmap_params_resolution_key", "unknown key", *P,
     setup=(*RAW, put("p.yaml", "resolution: 0.05\n")), names="p.yaml")
N2 = (copy("nav2.yaml", "n.yaml"),)
NP = (*GT, "--params", "{c}/n.yaml")


def nav2_edit(fn) -> Setup:
    """The fixtures' Nav2 file, changed by ``fn(doc)`` (in place), written as YAML."""
    def run(c: Path, w: Path) -> None:
        doc = yaml.safe_load((w / "nav2.yaml").read_text())
        fn(doc)
        (c / "n.yaml").write_text(yaml.safe_dump(doc))
    return run


def _sem(doc):
    return doc["semantic_costmap"]["semantic_costmap"]["ros__parameters"]


case("costmap_nav2_valid", "baseline", *NP, expect="accept", setup=(*RAW, *N2),
     check=exists("cm/000000_semantic.pgm"))
case("costmap_nav2_truncated", "truncated file", *NP, setup=(*RAW, *N2, truncate("n.yaml",
                                                                                 0.45)),
     names="n.yaml")
case("costmap_nav2_robot_radius_text", "number vs name", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).update(robot_radius="big"))), names="n.yaml")
case("costmap_nav2_robot_radius_nan", "NaN/inf", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).update(robot_radius=float("nan")))),
     names="n.yaml")
case("costmap_nav2_plugins_mapping", "mapping vs list", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).update(plugins={"a": 1}))), names="n.yaml")
case("costmap_nav2_plugins_string", "wrong type", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).update(plugins="semantic_human"))),
     names="n.yaml")
case("costmap_nav2_track_unknown_text", "string vs bool", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).update(track_unknown_space="maybe"))),
     names="n.yaml")
case("costmap_nav2_params_yaml_garbage", "wrong content", *NP,
     setup=(*RAW, nav2_edit(lambda d: d["riskmap_costmap"]["riskmap_costmap"][
         "ros__parameters"].update(params_yaml="[unclosed"))), names="n.yaml")
case("costmap_nav2_params_yaml_tag", "code in data", *NP,
     setup=(*RAW, nav2_edit(lambda d: d["riskmap_costmap"]["riskmap_costmap"][
         "ros__parameters"].update(params_yaml="a: !!python/object/apply:os.getcwd []"))),
     names="n.yaml")
case("costmap_nav2_class_layer_missing", "missing key", *NP,
     setup=(*RAW, nav2_edit(lambda d: _sem(d).pop(_sem(d)["plugins"][0]))), names="n.yaml")

# -- --set
for nm, value in (("no_equals", "human.inflation_radius"), ("no_key", "=3"),
                  ("empty_value", "human.inflation_radius="),
                  ("unknown_class", "forklift.inflation_radius=1"),
                  ("two_equals", "human.inflation_radius=1=2"),
                  ("python_tag", "keepout.polygons=!!python/object/apply:os.getcwd []"),
                  ("overflow", "human.inflation_radius=1e400"),
                  ("negative_radius", "inscribed_radius=-0.3"),
                  ("list_for_number", "human.cost_scaling_factor=[1, 2]"),
                  ("plugins_unknown", "plugins=obstacle,inflation,teleport"),
                  ("plugins_empty", "plugins="), ("deep_key", "human.inflation_radius.x=1")):
    case(f"costmap_set_{nm}", "bad --set", *GT, "--set", value, setup=RAW)
case("costmap_set_duplicated", "duplicated flag", *GT, "--set", "human.inflation_radius=2.5",
     "--set", "human.inflation_radius=1.5", expect="accept", setup=RAW,
     check=exists("cm/000000_semantic.pgm"))

# -- tools/costmap.py --run: one frame through the trained run
FR = ("--image", "{w}/" + IMG0, "--depth", "{w}/" + DEPTH0, "--camera", "{w}/" + CAM0)
RUNF = (CM, "--run", RUN, *FR, "--out", "{c}/cm")
RUNC = (CM, "--run", "{c}/run", *FR, "--out", "{c}/cm")
RUNCOPY = (copy("sweep/safety_plain", "run"),)
OP = "run/operating_points.json"
case("costmap_run_valid", "baseline", *RUNF, expect="accept",
     check=exists("cm/000000_semantic.pgm"))
case("costmap_run_score_above_one", "bad number", *RUNF, "--score-thresh", "1.5",
     names="--score-thresh")
case("costmap_run_score_nan", "NaN/inf", *RUNF, "--score-thresh", "nan",
     names="--score-thresh")
case("costmap_run_no_weights", "run missing a file", *RUNC,
     setup=(*RUNCOPY, remove("run/heads/model_final.pth")), names="run")
case("costmap_run_weights_truncated", "truncated file", *RUNC,
     setup=(*RUNCOPY, truncate("run/heads/model_final.pth", 0.3)), names="model_final.pth")
case("costmap_run_weights_garbage", "binary garbage", *RUNC,
     setup=(*RUNCOPY, garbage("run/heads/model_final.pth", 10000)), names="model_final.pth")
case("costmap_run_weights_empty", "empty file", *RUNC,
     setup=(*RUNCOPY, put("run/heads/model_final.pth", b"")), names="model_final.pth")
case("costmap_run_weights_folder", "folder for file", *RUNC,
     setup=(*RUNCOPY, remove("run/heads/model_final.pth"), mkdir("run/heads/model_final.pth")),
     names="model_final.pth")
for nm, text in (("empty", ""), ("garbage", "\x00\x01\xff{"), ("list", "[0.3, 0.4]"),
                 ("thresholds_list", '{"thresholds": [0.3]}'),
                 ("threshold_text", '{"thresholds": {"human": "low"}}'),
                 ("threshold_nan", '{"thresholds": {"human": NaN}}'),
                 ("threshold_bool", '{"thresholds": {"human": true}}'),
                 ("unknown_class", '{"thresholds": {"forklift": 0.3}}'),
                 ("default_two", '{"thresholds": {}, "default": 2.0}'),
                 ("truncated", '{"thresholds": {"human": 0.3, "sta'),
                 ("latin1", '{"thresholds": {"human": 0.3}, "n\xf6te": 1}')):
    case(f"costmap_run_operating_points_{nm}", "malformed operating points", *RUNC,
         setup=(*RUNCOPY, put(OP, text.encode("latin-1"))), names="operating_points.json")
case("costmap_run_operating_points_folder", "folder for file", *RUNC,
     setup=(*RUNCOPY, remove(OP), mkdir(OP)), names="operating_points.json")
case("costmap_run_image_missing", "missing file", CM, "--run", RUN, "--image", "{c}/no.png",
     *FR[2:], "--out", "{c}/cm", names="no.png")
case("costmap_run_image_garbage", "binary garbage", CM, "--run", RUN, "--image", "{c}/g.png",
     *FR[2:], "--out", "{c}/cm", setup=garbage("g.png"), names="g.png")
case("costmap_run_image_empty", "empty file", CM, "--run", RUN, "--image", "{c}/g.png",
     *FR[2:], "--out", "{c}/cm", setup=put("g.png", b""), names="g.png")
case("costmap_run_image_truncated", "truncated file", CM, "--run", RUN, "--image",
     "{c}/" + IMG0, *FR[2:], "--out", "{c}/cm", setup=(*RAW, truncate(IMG0, 0.4)),
     names="000000.png")
case("costmap_run_image_wrong_size", "wrong size", CM, "--run", RUN, "--image", "{c}/s.png",
     *FR[2:], "--out", "{c}/cm", setup=png("s.png", np.zeros((40, 50, 3), np.uint8)),
     names="s.png")
case("costmap_run_image_gray", "valid but odd", CM, "--run", RUN, "--image", "{c}/g.png",
     *FR[2:], "--out", "{c}/cm", setup=png("g.png", np.zeros((96, 96), np.uint8)),
     expect="accept", check=exists("cm/g_semantic.pgm"))
case("costmap_run_image_folder", "folder for file", CM, "--run", RUN, "--image", "{c}/d.png",
     *FR[2:], "--out", "{c}/cm", setup=mkdir("d.png"), names="d.png")
case("costmap_run_image_bomb", "huge size", CM, "--run", RUN, "--image", "{c}/b.png",
     *FR[2:], "--out", "{c}/cm", setup=bomb_png("b.png", 100000, 100000), names="b.png")
RD = (CM, "--run", RUN, "--image", "{w}/" + IMG0, "--camera", "{w}/" + CAM0, "--out", "{c}/cm",
      "--depth")
case("costmap_run_depth_object_npy", "wrong type", *RD, "{c}/d.npy",
     setup=npy("d.npy", np.array([[None] * 96] * 96, dtype=object)), names="d.npy")
case("costmap_run_depth_garbage_npy", "binary garbage", *RD, "{c}/d.npy",
     setup=garbage("d.npy"), names="d.npy")
case("costmap_run_depth_3d_npy", "wrong size", *RD, "{c}/d.npy",
     setup=npy("d.npy", np.ones((96, 96, 3), np.float32)), names="d.npy")
case("costmap_run_depth_txt", "wrong type", *RD, "{c}/d.txt", setup=put("d.txt", "3.0\n"),
     names="d.txt")
case("costmap_run_depth_uint16_mm", "valid but odd", *RD, "{c}/d.npy", expect="either",
     setup=npy("d.npy", np.full((96, 96), 3000, np.uint16)), names="d.npy")
case("costmap_run_camera_missing", "missing file", CM, "--run", RUN, *FR[:4], "--camera",
     "{c}/no.json", "--out", "{c}/cm", names="no.json")
case("costmap_run_prev_frame_missing", "missing file", *RUNF, "--prev-frame", "{c}/p.png",
     "{w}/" + DEPTH0, "{w}/" + CAM0, names="p.png")
case("costmap_run_run_is_raw", "file for folder", CM, "--run", "{w}/raw", *FR, "--out",
     "{c}/cm", names="raw")
case("costmap_run_out_is_weights", "output inside input", CM, "--run", "{c}/run", *FR,
     "--out", "{c}/run/heads", "--name", "model_final", expect="either",
     setup=RUNCOPY, names="--out")


# -- tools/costmap.py --sequence: a drive fused over time
SEQ = (copy("seq"),)
SQ = "{c}/seq/layout_0000"
DRIVE = (CM, "--sequence", SQ, "--ground-truth", "--out", "{c}/fused")
SJ = "seq/layout_0000/sequence.json"
case("costmap_seq_valid", "baseline", *DRIVE, "--max-frames", "3", expect="accept", setup=SEQ,
     check=exists("fused/fused_semantic.pgm", "fused/fused_fusion.json"))
case("costmap_seq_no_sequence_json", "run missing a file", *DRIVE,
     setup=(*SEQ, remove(SJ)), names="layout_0000")
case("costmap_seq_sequence_json_empty", "empty file", *DRIVE, setup=(*SEQ, put(SJ, "")),
     names="sequence.json")
case("costmap_seq_sequence_json_garbage", "binary garbage", *DRIVE,
     setup=(*SEQ, garbage(SJ)), names="sequence.json")
case("costmap_seq_sequence_json_truncated", "truncated file", *DRIVE,
     setup=(*SEQ, truncate(SJ, 0.5)), names="sequence.json")
case("costmap_seq_frames_empty", "wrong content", *DRIVE,
     setup=(*SEQ, edit_json(SJ, lambda d: {**d, "frames": [], "num_frames": 0})),
     names="sequence.json")
case("costmap_seq_frames_mapping", "mapping vs list", *DRIVE,
     setup=(*SEQ, edit_json(SJ, lambda d: {**d, "frames": {"0": d["frames"][0]}})),
     names="sequence.json")
case("costmap_seq_fps_text", "number vs name", *DRIVE,
     setup=(*SEQ, edit_json(SJ, lambda d: {**d, "fps": "ten"})), names="sequence.json")
case("costmap_seq_times_backwards", "wrong content", *DRIVE,
     setup=(*SEQ, edit_json(SJ, lambda d: {**d, "frames": [{**f, "t": 1.0 - f["t"]}
                                                        for f in d["frames"]]})),
     names="sequence.json")
case("costmap_seq_duplicate_stems", "wrong content", *DRIVE,
     setup=(*SEQ, edit_json(SJ, lambda d: {**d, "frames": [{**f, "stem": "000000"}
                                                        for f in d["frames"]]})),
     names="sequence.json")
case("costmap_seq_frame_depth_missing", "run missing a file", *DRIVE,
     setup=(*SEQ, remove("seq/layout_0000/depth/000005.exr")), names="000005")
case("costmap_seq_frame_depth_garbage", "binary garbage", *DRIVE,
     setup=(*SEQ, garbage("seq/layout_0000/depth/000003.exr")), names="000003.exr")
case("costmap_seq_frame_image_truncated", "truncated file", *DRIVE,
     setup=(*SEQ, truncate("seq/layout_0000/images/000002.png", 0.3)), expect="either",
     names="000002.png")
case("costmap_seq_frame_index_wrong_size", "wrong size", *DRIVE,
     setup=(*SEQ, exr("seq/layout_0000/index/000004.exr",
                      {"index": np.zeros((10, 10), np.float32)})), names="000004.exr")
case("costmap_seq_camera_file_garbage", "binary garbage", *DRIVE,
     setup=(*SEQ, garbage("seq/layout_0000/cameras/000001.json")), names="000001.json")
case("costmap_seq_is_file", "file for folder", CM, "--sequence", "{c}/f", "--ground-truth",
     "--out", "{c}/fused", setup=put("f", "x"), names="f")
case("costmap_seq_empty_folder", "empty folder", CM, "--sequence", "{c}/empty",
     "--ground-truth", "--out", "{c}/fused", setup=mkdir("empty"), names="empty")
case("costmap_seq_symlink_loop", "symlink loop", CM, "--sequence", "{c}/loop",
     "--ground-truth", "--out", "{c}/fused", setup=symlink("loop", "loop"), names="loop")
case("costmap_seq_render_root_two_layouts", "valid but odd", CM, "--sequence", "{c}/seq",
     "--ground-truth", "--out", "{c}/fused", "--max-frames", "2", expect="either",
     setup=(*SEQ, copy("seq/layout_0000", "seq/layout_0001")), names="--sequence")
case("costmap_seq_max_frames_zero", "bad number", *DRIVE, "--max-frames", "0", setup=SEQ,
     names="--max-frames")
case("costmap_seq_strip_count_negative", "bad number", *DRIVE, "--strip", "{c}/s.png",
     "--strip-count", "-2", setup=SEQ, names="--strip-count")
case("costmap_seq_max_rays_huge", "huge size", *DRIVE, "--max-rays", str(10**12),
     "--max-frames", "2", expect="either", setup=SEQ, names="--max-rays")
case("costmap_seq_video_unknown_suffix", "wrong type", *DRIVE, "--video", "{c}/v.docx",
     "--max-frames", "2", setup=SEQ, names="v.docx", expect="either")
case("costmap_seq_video_is_folder", "folder for file", *DRIVE, "--video", "{c}/v.mp4",
     setup=(*SEQ, mkdir("v.mp4")), names="v.mp4")
case("costmap_seq_strip_is_folder", "folder for file", *DRIVE, "--strip", "{c}/s.png",
     setup=(*SEQ, mkdir("s.png")), names="s.png")
case("costmap_seq_video_onto_input", "output inside input", *DRIVE, "--video",
     "{c}/" + SJ, setup=SEQ, names="sequence.json")
case("costmap_seq_strip_onto_input_image", "output inside input", *DRIVE, "--strip",
     "{c}/seq/layout_0000/images/000000.png", setup=SEQ, names="000000.png")
case("costmap_seq_out_is_sequence", "output inside input", CM, "--sequence", SQ,
     "--ground-truth", "--out", SQ, "--name", "scene", setup=SEQ, expect="either",
     names="--out")  # new files beside the inputs, none replaced
case("costmap_seq_rosbag_into_sequence", "output inside input", *DRIVE, "--rosbag",
     "{c}/seq/layout_0000/images", setup=SEQ, names="images")
case("costmap_seq_export_onto_sequence", "output inside input", *DRIVE, "--export-rosbag",
     SQ, setup=SEQ, names="layout_0000")
case("costmap_seq_nav2_onto_params", "output inside input", *DRIVE, "--params", "{c}/p.yaml",
     "--nav2-params", "{c}/p.yaml", setup=(*SEQ, copy("params.yaml", "p.yaml")),
     names="p.yaml")
case("costmap_seq_depth_encoding_bad", "wrong type", *DRIVE, "--export-rosbag", "{c}/bag",
     "--depth-encoding", "16UC3", setup=SEQ, names="--depth-encoding")
case("costmap_seq_sync_tolerance_nan", "NaN/inf", CM, "--from-rosbag", "{c}/bag", "--run", RUN,
     "--out", "{c}/fused", "--sync-tolerance", "nan", setup=mkdir("bag"),
     names="--sync-tolerance")
case("costmap_bag_metadata_garbage", "binary garbage", CM, "--from-rosbag", "{c}/bag", "--run",
     RUN, "--out", "{c}/fused", setup=garbage("bag/metadata.yaml"), names="metadata.yaml")
case("costmap_bag_metadata_empty", "empty file", CM, "--from-rosbag", "{c}/bag", "--run", RUN,
     "--out", "{c}/fused", setup=put("bag/metadata.yaml", ""), names="bag")
case("costmap_bag_db_missing", "run missing a file", CM, "--from-rosbag", "{c}/bag", "--run",
     RUN, "--out", "{c}/fused",
     setup=put("bag/metadata.yaml", "rosbag2_bagfile_information:\n  version: 5\n  "
               "storage_identifier: sqlite3\n  relative_file_paths: [bag_0.db3]\n  "
               "topics_with_message_count: []\n"), names="bag")
case("costmap_bag_db_garbage", "binary garbage", CM, "--from-rosbag", "{c}/bag", "--run",
     RUN, "--out", "{c}/fused",
     setup=(put("bag/metadata.yaml", "rosbag2_bagfile_information:\n  version: 5\n  "
                "storage_identifier: sqlite3\n  relative_file_paths: [bag_0.db3]\n  "
                "topics_with_message_count: []\n"), garbage("bag/bag_0.db3")), names="bag")
case("costmap_nav2_out_is_folder", "folder for file", CM, "--nav2-params", "{c}/d",
     setup=mkdir("d"), names="d")
case("costmap_nav2_out_new_folder", "valid but odd", CM, "--nav2-params", "{c}/a/b/n.yaml",
     expect="accept", check=exists("a/b/n.yaml"))
case("costmap_nav2_out_bad_set", "bad --set", CM, "--nav2-params", "{c}/n.yaml", "--set",
     "human.inflation_radius=nan", names="inflation_radius")
case("costmap_nav2_alone_size_nan", "NaN/inf", CM, "--nav2-params", "{c}/n.yaml", "--size",
     "nan", "10", names="--size")
case("costmap_nav2_resolution_zero", "bad number", CM, "--nav2-params", "{c}/n.yaml",
     "--resolution", "0", names="--resolution")
case("costmap_no_arguments", "missing option", CM, names="--run")

# -- tools/render_dataset.py: argument faults (each must fail before Blender renders)
RD_ = ("tools/render_dataset.py", "--out", "{c}/r", "--num-images", "1", "--resolution",
       "32x24", "--samples", "1", "--no-progress")
option_cases("render", "render option", RD_, (
        ("resolution_zero", ("--resolution", "0x0"), "--resolution"),
        ("resolution_half", ("--resolution", "64x"), "--resolution"),
        ("resolution_words", ("--resolution", "widexhigh"), "--resolution"),
        ("resolution_huge", ("--resolution", "200000x200000"), "--resolution"),
        ("resolution_negative", ("--resolution", "-64x48"), "--resolution"),
        ("samples_zero", ("--samples", "0"), "--samples"),
        ("num_images_negative", ("--num-images", "-5"), "--num-images"),
        ("people_one_number", ("--people", "3"), "--people"),
        ("people_negative", ("--people=-1,2",), "--people"),
        ("yaw_reversed", ("--yaw", "10,-10"), "--yaw"),
        ("yaw_nan", ("--yaw", "nan,nan"), "--yaw"),
        ("pitch_beyond", ("--pitch=-200,200",), "--pitch"),
        ("focal_zero", ("--focal-mm", "0"), "--focal-mm"),
        ("focal_nan", ("--focal-mm", "nan"), "--focal-mm"),
        ("coverage_above_one", ("--min-coverage", "2"), "--min-coverage"),
        ("coverage_nan", ("--min-coverage", "nan"), "--min-coverage"),
        ("max_attempts_zero", ("--max-attempts", "0"), "--max-attempts"),
        ("images_per_layout_zero", ("--images-per-layout", "0"), "--images-per-layout"),
        ("shard_beyond", ("--shard", "3/2"), "--shard"),
        ("shard_of_zero", ("--shard", "0/0"), "--shard"),
        ("shard_words", ("--shard", "first"), "--shard"),
        ("threads_negative", ("--threads", "-2"), "--threads"),
        ("fps_zero", ("--sequence", "--fps", "0"), "--fps"),
        ("fps_nan", ("--sequence", "--fps", "nan"), "--fps"),
        ("speed_negative", ("--sequence", "--speed", "-1"), "--speed"),
        ("scenario_unknown", ("--sequence", "--scenario", "tornado"), "tornado"),
        ("scenario_empty", ("--sequence", "--scenario", ","), "--scenario"),
        ("hdri_missing", ("--hdri", "{c}/sky.hdr"), "sky.hdr"),
        ("hdri_folder", ("--hdri", "{c}/sky"), "sky"),
        ("hdri_garbage", ("--hdri", "{c}/g.exr"), "g.exr"),
        ("scene_missing", ("--scene", "{c}/s.blend"), "s.blend"),
        ("scene_folder", ("--scene", "{c}/sky"), "sky"),
        ("hdri_strength_negative", ("--hdri-strength", "-1"), "--hdri-strength"),
        ("camera_threshold_beyond", ("--camera-threshold", "2"), "--camera-threshold"),
        ("shards_zero", ("--cluster", "local", "--shards", "0"), "--shards"),
        ("cpus_zero", ("--cluster", "local", "--shards", "1", "--cpus-per-shard", "0"),
         "--cpus-per-shard"),
        ("timeout_zero", ("--cluster", "local", "--shards", "1", "--timeout-min", "0"),
         "--timeout-min"),
        ("out_symlink_loop", ("--out", "{c}/loop"), "loop")),
             setup=(mkdir("sky"), garbage("g.exr"), symlink("loop", "loop")), timeout=90)
case("render_status_missing_out", "valid but odd", "tools/render_dataset.py", "--out",
     "{c}/none", "--status", expect="either", names="none")
case("render_status_garbage_manifest", "binary garbage", "tools/render_dataset.py", "--out",
     "{c}/r", "--status", setup=garbage("r/manifest.json"), expect="either",
     names="render array")  # the manifest is read only with the array's record
case("render_tiny_unicode_out", "unicode name", *RD_[:2], "{c}/Bilder ä", *RD_[3:],
     expect="accept", check=exists("Bilder ä/layout_0000/images/000000.png"), timeout=240)
case("render_tiny_duplicated_flags", "duplicated flag", *RD_, "--samples", "2", "--seed", "3",
     "--seed", "4", expect="accept", check=exists("r/layout_0000/depth/000000.exr"),
     timeout=240)

# -- tools/build_coco.py: corrupted raw folders
BC = ("tools/build_coco.py", "--src", "{c}/raw", "--out", "{c}/ds", "--workers", "1")
# A build that fails at an image keeps the cache of those before it, to resume from
# (docs/guarantees.md): only that may stay.
CACHE = ("ds", ".build_cache", ".build_cache/*", "ds/.build_cache", "ds/.build_cache/*",
         "raw/.build_cache", "raw/.build_cache/*")
for nm, fault, setup, named in (
        ("index_missing", "run missing a file", (remove("raw/index/000003.exr"),), "000003"),
        ("index_garbage", "binary garbage", (garbage("raw/index/000004.exr"),), "000004.exr"),
        ("index_truncated", "truncated file", (truncate("raw/index/000005.exr", 0.5),),
         "000005.exr"),
        ("index_empty", "empty file", (put("raw/index/000006.exr", b""),), "000006.exr"),
        ("index_wrong_size", "wrong size", (exr("raw/index/000007.exr",
                                                {"index": np.zeros((40, 50), np.float32)}),),
         "000007"),
        ("index_all_background", "valid but odd", (exr("raw/index/000001.exr",
                                                      {"index": np.zeros((96, 96),
                                                                         np.float32)}),),
         "000001.exr"),
        ("index_nan", "NaN/inf", (exr("raw/index/000002.exr",
                                      {"index": np.full((96, 96), np.nan, np.float32)}),),
         "000002.exr"),
        ("index_negative", "bad number", (exr("raw/index/000002.exr",
                                              {"index": np.full((96, 96), -3.0, np.float32)}),),
         "000002.exr"),
        ("index_unknown_instance", "wrong content",
         (exr("raw/index/000008.exr", {"index": np.full((96, 96), 777.0, np.float32)}),),
         "777"),
        ("image_missing", "run missing a file", (remove("raw/images/000009.png"),), "000009"),
        ("image_garbage", "binary garbage", (garbage("raw/images/000010.png"),), "000010.png"),
        ("image_truncated", "truncated file", (truncate("raw/images/000011.png", 0.4),),
         "000011.png"),
        ("image_wrong_size", "wrong size", (png("raw/images/000003.png",
                                                np.zeros((50, 60, 3), np.uint8)),), "000003"),
        ("image_folder", "folder for file", (remove("raw/images/000004.png"),
                                             mkdir("raw/images/000004.png")), "000004.png"),
        ("scene_missing", "run missing a file", (remove("raw/scene.json"),), "scene.json"),
        ("scene_garbage", "binary garbage", (garbage("raw/scene.json"),), "scene.json"),
        ("scene_list", "mapping vs list", (put("raw/scene.json", "[]"),), "scene.json"),
        ("scene_instances_list", "mapping vs list",
         (edit_json("raw/scene.json", lambda d: {**d, "instances": list(d["instances"])}),),
         "scene.json"),
        ("scene_unknown_category", "wrong content",
         (edit_json("raw/scene.json", lambda d: {**d, "instances": {
             k: {**v, "category": "unicorn"} for k, v in d["instances"].items()}}),),
         "unicorn"),
        ("scene_category_number", "number vs name",
         (edit_json("raw/scene.json", lambda d: {**d, "instances": {
             k: {**v, "category": 7} for k, v in d["instances"].items()}}),), "scene.json"),
        ("scene_latin1", "wrong encoding",
         (put("raw/scene.json", '{"instances": {"1": {"object": "Gerät", "category": "rack"}}}'
              .encode("latin-1")),), "scene.json"),
        ("scene_symlink_loop", "symlink loop", (symlink("raw/scene.json", "scene.json"),),
         "scene.json"),
        ("camera_garbage", "binary garbage", (garbage("raw/cameras/000000.json"),),
         "000000.json"),
        ("index_symlink_loop", "symlink loop", (symlink("raw/index/000000.exr", "000000.exr"),),
         "000000.exr")):
    case(f"build_{nm}", fault, *BC, setup=(*RAW, *setup), names=named, allow=CACHE,
         expect=("either" if nm in ("camera_garbage", "image_missing") else "accept"
                 if nm == "index_all_background" else "refuse"))
case("build_src_missing", "missing file", *BC[:2], "{c}/nope", *BC[3:], names="nope")
case("build_src_is_file", "file for folder", *BC[:2], "{c}/f", *BC[3:], setup=put("f", "x"),
     names="f")
case("build_src_empty_folder", "empty folder", *BC[:2], "{c}/empty", *BC[3:],
     setup=mkdir("empty"), names="empty")
case("build_src_no_images", "empty folder", *BC,
     setup=(put_json("raw/scene.json", {"instances": {}}), mkdir("raw/images"),
            mkdir("raw/index")), names="raw")
case("build_src_twice", "duplicated flag", "tools/build_coco.py", "--src", "{c}/raw",
     "{c}/raw", "--out", "{c}/ds", "--workers", "1", setup=RAW, expect="either",
     names="--src", allow=CACHE)
case("build_src_unicode", "unicode name", "tools/build_coco.py", "--src", "{c}/Roh daten ö",
     "--out", "{c}/ds", "--workers", "1", "--split", "8,2,2", setup=copy("raw", "Roh daten ö"),
     expect="accept", check=exists("ds/annotations/safety_train.json"))
case("build_out_inside_src", "output inside input", *BC[:4], "{c}/raw/ds", "--workers", "1",
     setup=RAW, expect="either", names="--out", allow=CACHE)
case("build_out_is_src", "output inside input", *BC[:4], "{c}/raw", "--workers", "1",
     setup=RAW, expect="either", names="--out", allow=CACHE)
for nm, split in (("zeros", "0,0,0"), ("two", "8,4"), ("nan", "nan,0.5,0.5"),
                  ("negative", "-1,5,6"), ("over_one", "0.5,0.5,0.5"), ("words", "a,b,c"),
                  ("too_many", "100,1,1"), ("inf", "inf,0,0")):
    case(f"build_split_{nm}", "NaN/inf" if nm in ("nan", "inf") else "bad number", *BC,
         "--split", split, setup=RAW, names="--split")
case("build_split_by_layout_one_layout", "valid but odd", *BC, "--split-by", "layout",
     "--split", "0.5,0.25,0.25", setup=RAW, expect="either", names="layout", allow=CACHE)
case("build_groupings_unknown", "wrong content", *BC, "--groupings", "colour", setup=RAW,
     names="colour")
case("build_groupings_empty", "valid but odd", *BC, "--groupings", setup=RAW, expect="either",
     names="--groupings", allow=CACHE)
case("build_workers_zero", "bad number", *BC[:-1], "0", setup=RAW, names="--workers")
case("build_min_area_huge", "valid but odd", *BC, "--min-area", str(10**12), setup=RAW,
     expect="either", names="--min-area", allow=CACHE)
case("build_seed_huge", "huge size", *BC, "--seed", str(2**80), setup=RAW, expect="either",
     names="--seed", allow=CACHE)
case("build_license_unicode", "unicode name", *BC, "--license", "CC-BY ✓ 4.0", "--split",
     "8,2,2", setup=RAW, expect="accept", check=exists("ds/annotations/safety_val.json"))
case("build_out_symlink_loop", "symlink loop", *BC[:4], "{c}/loop", "--workers", "1",
     setup=(*RAW, symlink("loop", "loop")), names="loop")


# -- tools/make_tables.py: results.json and evaldata.npz malformed
MT = ("tools/make_tables.py", "{c}/sweep", "--out", "{c}/t/t2.tex", "--bootstrap", "0")
SWEEP = (copy("sweep"),)
RJ = "sweep/safety_plain/results.json"
EV = "sweep/safety_plain/inference/evaldata.npz"
case("tables_valid", "baseline", *MT, setup=SWEEP, expect="accept",
     check=exists("t/t2.tex", "t/t2.md", "t/t2.csv"))
for nm, fault, setup in (("empty", "empty file", put(RJ, "")),
                         ("garbage", "binary garbage", garbage(RJ)),
                         ("truncated", "truncated file", truncate(RJ, 0.5)),
                         ("list", "mapping vs list", put(RJ, "[1, 2]")),
                         ("latin1", "wrong encoding",
                          put(RJ, '{"grouping": "safety", "n\xf6te": 1}'.encode("latin-1"))),
                         ("folder", "folder for file", (remove(RJ), mkdir(RJ)))):
    case(f"tables_results_{nm}", fault, *MT, setup=(*SWEEP, *(setup if isinstance(
        setup, tuple) else (setup,))), expect="either", names="results.json",
         check=mentions("results.json", then=exists("t/t2.tex")))
for nm, fault, fn in (
        ("ap50_text", "number vs name", lambda d: {**d, "bbox": {**d["bbox"], "AP50": "high"}}),
        ("ap50_infinity", "NaN/inf", lambda d: {**d, "bbox": {**d["bbox"], "AP50": math.inf}}),
        ("ap50_negative", "bad number", lambda d: {**d, "bbox": {**d["bbox"], "AP50": -5.0}}),
        ("ap50_above_100", "bad number", lambda d: {**d, "bbox": {**d["bbox"], "AP50": 250.0}}),
        ("per_class_list", "mapping vs list",
         lambda d: {**d, "bbox": {**d["bbox"], "per_class_AP50": [1.0, 2.0, 3.0]}}),
        ("bbox_list", "mapping vs list", lambda d: {**d, "bbox": [d["bbox"]]}),
        ("grouping_number", "number vs name", lambda d: {**d, "grouping": 3}),
        ("grouping_unknown", "wrong content", lambda d: {**d, "grouping": "colour"}),
        ("augment_text", "string vs bool", lambda d: {**d, "augment": "no"}),
        ("per_class_unknown_class", "wrong content",
         lambda d: {**d, "bbox": {**d["bbox"], "per_class_AP50": {"unicorn": 5.0}}})):
    case(f"tables_results_{nm}", fault, *MT, setup=(*SWEEP, edit_json(RJ, fn)),
         expect="refuse" if nm in ("ap50_text", "ap50_infinity", "ap50_negative",
                                   "ap50_above_100", "grouping_number") else "either",
         names="results.json", check=mentions("results.json", then=exists("t/t2.tex")))
MTB = (*MT[:-1], "20")
case("tables_evaldata_garbage", "binary garbage", *MTB, setup=(*SWEEP, garbage(EV)),
     names="evaldata.npz", expect="either", check=mentions("evaldata.npz"))
case("tables_evaldata_truncated", "truncated file", *MTB, setup=(*SWEEP, truncate(EV, 0.5)),
     names="evaldata.npz", expect="either", check=mentions("evaldata.npz"))
case("tables_evaldata_wrong_keys", "wrong content", *MTB,
     setup=(*SWEEP, remove(EV), npy("sweep/safety_plain/inference/evaldata.npy", [1]),
            lambda c, w: os.replace(c / "sweep/safety_plain/inference/evaldata.npy", c / EV)),
     names="evaldata.npz", expect="either", check=mentions("evaldata.npz"))
case("tables_bootstrap_negative", "bad number", *MT[:-1], "-1", setup=SWEEP,
     names="--bootstrap")
case("tables_bootstrap_huge", "huge size", *MT[:-1], str(10**12), setup=SWEEP,
     names="--bootstrap", timeout=90)
case("tables_out_is_folder", "folder for file", *MT[:2], "--out", "{c}/t", "--bootstrap", "0",
     setup=(*SWEEP, mkdir("t")), names="t")
case("tables_out_md", "output paths collide", *MT[:2], "--out", "{c}/t/t2.md", "--bootstrap",
     "0", setup=SWEEP, names="--out")
case("tables_out_csv_onto_results", "output inside input", *MT[:2], "--out",
     "{c}/sweep/safety_plain/results.tex", "--bootstrap", "0", setup=SWEEP, expect="accept",
     check=exists("sweep/safety_plain/results.tex"))
case("tables_sweep_is_file", "file for folder", "tools/make_tables.py", "{c}/f", "--out",
     "{c}/t/t2.tex", setup=put("f", "x"), names="f")
case("tables_sweep_symlink_loop", "symlink loop", "tools/make_tables.py", "{c}/loop", "--out",
     "{c}/t/t2.tex", setup=symlink("loop", "loop"), names="loop")
case("tables_bootstrap_seed_negative", "bad number", *MT[:-1], "5", "--bootstrap-seed", "-1",
     setup=SWEEP, names="--bootstrap-seed")
case("tables_unicode_sweep", "unicode name", "tools/make_tables.py", "{c}/Läufe", "--out",
     "{c}/t/t2.tex", "--bootstrap", "0", setup=copy("sweep", "Läufe"), expect="accept",
     check=exists("t/t2.tex"))

# -- tools/plot_curves.py
PC = ("tools/plot_curves.py", "{c}/sweep", "--out", "{c}/p/curves.png")
MJ = "sweep/safety_plain/heads/metrics.json"
case("curves_valid", "baseline", *PC, setup=SWEEP, expect="accept",
     check=exists("p/curves.png", "p/curves.csv"))
case("curves_metrics_garbage", "binary garbage", *PC, setup=(*SWEEP, garbage(MJ)),
     names="metrics.json", expect="either", check=mentions("metrics.json"))
case("curves_metrics_truncated_line", "truncated file", *PC,
     setup=(*SWEEP, lambda c, w: (c / MJ).write_text((c / MJ).read_text()
                                                     + '{"iteration": 9, "to')),
     expect="accept", check=exists("p/curves.png"))
case("curves_metrics_nan_loss", "NaN/inf", *PC,
     setup=(*SWEEP, put(MJ, '{"iteration": 0, "total_loss": NaN}\n{"iteration": 1, '
                            '"total_loss": Infinity}\n')), expect="either", names="metrics.json")
case("curves_metrics_list_lines", "mapping vs list", *PC,
     setup=(*SWEEP, put(MJ, "[1, 2]\n[3]\n")), expect="either", names="metrics.json",
     check=mentions("metrics.json"))
case("curves_results_garbage", "binary garbage", *PC, setup=(*SWEEP, garbage(RJ)),
     expect="either", names="results.json", check=mentions("results.json"))
case("curves_threads_zero", "bad number", *PC, "--threads", "0", setup=SWEEP,
     names="--threads")
case("curves_csv_same_as_png", "output paths collide", *PC, "--csv", "{c}/p/curves.png",
     setup=SWEEP, names="--csv")
case("curves_out_is_folder", "folder for file", *PC[:2], "--out", "{c}/p", setup=(*SWEEP,
                                                                              mkdir("p")),
     names="p")
case("curves_sweep_missing", "missing file", "tools/plot_curves.py", "{c}/nope", "--out",
     "{c}/p/c.png", names="nope")
case("curves_sweep_empty", "empty folder", "tools/plot_curves.py", "{c}/empty", "--out",
     "{c}/p/c.png", setup=mkdir("empty"), names="empty")
case("curves_both_forms", "duplicated flag", *PC, "--sweep", "{c}/sweep", setup=SWEEP,
     names="sweep")

# -- tools/reevaluate.py
RE = ("tools/reevaluate.py", "{c}/run")
PRED = "run/inference/instances_predictions.pth"
case("reevaluate_valid", "baseline", *RE, setup=RUNCOPY, expect="accept")
case("reevaluate_predictions_missing", "run missing a file", *RE, "--write",
     setup=(*RUNCOPY, remove(PRED)), names="instances_predictions.pth")
case("reevaluate_predictions_garbage", "binary garbage", *RE, "--write",
     setup=(*RUNCOPY, garbage(PRED)), names="instances_predictions.pth")
case("reevaluate_predictions_truncated", "truncated file", *RE, "--write",
     setup=(*RUNCOPY, truncate(PRED, 0.5)), names="instances_predictions.pth")
case("reevaluate_predictions_wrong_content", "wrong content", *RE, "--write",
     setup=(*RUNCOPY, lambda c, w: torch.save({"a": 1}, _fresh(c / PRED))),
     names="instances_predictions.pth")
case("reevaluate_nms_above_one", "bad number", *RE, "--nms", "1.5", setup=RUNCOPY,
     names="--nms")
case("reevaluate_nms_nan", "NaN/inf", *RE, "--nms", "nan", setup=RUNCOPY, names="--nms")
case("reevaluate_dataset_unregistered", "unreadable dataset", *RE, setup=RUNCOPY,
     env={"DETECTRON2_DATASETS": "{c}/nodata"}, expect="either", names="cpu_demo")
case("reevaluate_dataset_annotations_garbage", "unreadable dataset", *RE, "--write",
     setup=(*RUNCOPY, copy("datasets"),
            garbage("datasets/cpu_demo/annotations/safety_test.json")),
     env={"DETECTRON2_DATASETS": "{c}/datasets"}, names="safety_test.json")
case("reevaluate_results_folder_write", "folder for file", *RE, "--write",
     setup=(*RUNCOPY, remove("run/results.json"), mkdir("run/results.json")),
     names="results.json")
case("reevaluate_run_is_file", "file for folder", "tools/reevaluate.py", "{c}/f",
     setup=put("f", "x"), names="f")

# -- tools/export_model.py
EX = ("tools/export_model.py", "{c}/run", "--out", "{c}/e/m.ts")
case("export_weights_truncated", "truncated file", *EX,
     setup=(*RUNCOPY, truncate("run/heads/model_final.pth", 0.5)), names="model_final.pth")
case("export_weights_garbage", "binary garbage", *EX,
     setup=(*RUNCOPY, garbage("run/heads/model_final.pth")), names="model_final.pth")
case("export_config_missing", "run missing a file", *EX,
     setup=(*RUNCOPY, remove("run/config.yaml")), names="config.yaml")
case("export_score_nan", "NaN/inf", *EX, "--score-thresh", "nan", setup=RUNCOPY,
     names="--score-thresh")
case("export_score_negative", "bad number", *EX, "--score-thresh", "-0.2", setup=RUNCOPY,
     names="--score-thresh")
case("export_format_empty", "wrong type", *EX, "--format", "", setup=RUNCOPY,
     names="--format")
case("export_out_is_folder", "folder for file", *EX[:2], "--out", "{c}/e",
     setup=(*RUNCOPY, mkdir("e")), names="e")
case("export_out_onto_weights", "output inside input", *EX[:2], "--out",
     "{c}/run/heads/model_final.pth", setup=RUNCOPY, names="model_final.pth")
case("export_out_onto_config", "output inside input", *EX[:2], "--out", "{c}/run/config.yaml",
     setup=RUNCOPY, names="config.yaml")
case("export_out_symlink_loop", "symlink loop", *EX[:2], "--out", "{c}/loop/m.ts",
     setup=(*RUNCOPY, symlink("loop", "loop")), names="loop")
case("export_unicode_out", "unicode name", *EX[:2], "--out", "{c}/Modell ü/m.ts",
     setup=RUNCOPY, expect="accept", check=exists("Modell ü/m.ts", "Modell ü/m.ts.json"),
     timeout=300)

# -- tools/gallery.py
GA = ("tools/gallery.py", "--runs", RUN, "--out", "{c}/g/g.png", "--images")
case("gallery_valid", "baseline", *GA, "{w}/photos", expect="accept",
     check=exists("g/g.png", "g/g.html"))
case("gallery_images_empty_folder", "empty folder", *GA, "{c}/ph", setup=mkdir("ph"),
     names="ph")
case("gallery_images_is_file", "file for folder", *GA, "{c}/f", setup=put("f", "x"),
     names="f")
case("gallery_images_only_text", "wrong type", *GA, "{c}/ph", setup=put("ph/readme.txt", "hi"),
     names="ph")
case("gallery_image_zero_bytes", "empty file", *GA, "{c}/ph",
     setup=(copy("photos", "ph"), put("ph/z.png", b"")), names="z.png")
case("gallery_image_text_as_png", "wrong type", *GA, "{c}/ph",
     setup=(copy("photos", "ph"), put("ph/t.png", "not a png")), names="t.png")
case("gallery_image_bomb", "huge size", *GA, "{c}/ph",
     setup=(copy("photos", "ph"), bomb_png("ph/b.png", 60000, 60000)), names="b.png")
case("gallery_image_one_pixel", "valid but odd", *GA, "{c}/ph",
     setup=png("ph/p.png", np.zeros((1, 1, 3), np.uint8)), expect="either", names="p.png",
     check=exists("g/g.png"))
case("gallery_image_rgba_16bit", "valid but odd", *GA, "{c}/ph",
     setup=(png("ph/a.png", np.zeros((40, 50, 4), np.uint8)),
            png("ph/b.png", np.zeros((40, 50), np.uint16))), expect="accept",
     check=exists("g/g.png"))
case("gallery_image_unicode_names", "unicode name", *GA, "{c}/Fotos ä",
     setup=copy("photos/a.png", "Fotos ä/Bild ü 1.png"), expect="accept",
     check=exists("g/g.png"))
case("gallery_image_symlink_loop", "symlink loop", *GA, "{c}/ph",
     setup=(copy("photos", "ph"), symlink("ph/loop.png", "loop.png")), names="loop.png",
     expect="either", check=exists("g/g.png"))
case("gallery_max_images_zero", "bad number", *GA, "{w}/photos", "--max-images", "0",
     names="--max-images")
case("gallery_max_images_negative", "bad number", *GA, "{w}/photos", "--max-images", "-2",
     names="--max-images")
case("gallery_score_nan", "NaN/inf", *GA, "{w}/photos", "--score-thresh", "nan",
     names="--score-thresh")
case("gallery_score_above_one", "bad number", *GA, "{w}/photos", "--score-thresh", "7",
     names="--score-thresh")
case("gallery_cell_width_huge", "huge size", *GA, "{w}/photos", "--cell-width", str(10**6),
     names="--cell-width")
case("gallery_out_is_folder", "folder for file", "tools/gallery.py", "--runs", RUN, "--out",
     "{c}/g", "--images", "{w}/photos", setup=mkdir("g"), names="g")
case("gallery_out_inside_images", "output inside input", "tools/gallery.py", "--runs", RUN,
     "--out", "{c}/ph/g.png", "--images", "{c}/ph", setup=copy("photos", "ph"),
     expect="either", names="--out")
case("gallery_out_onto_input_image", "output inside input", "tools/gallery.py", "--runs", RUN,
     "--out", "{c}/ph/a.png", "--images", "{c}/ph", setup=copy("photos", "ph"), names="a.png")
case("gallery_runs_missing", "missing file", *GA, "{w}/photos", "--runs", "{c}/norun",
     names="norun")
case("gallery_runs_twice", "duplicated flag", "tools/gallery.py", "--runs", RUN, RUN, "--out",
     "{c}/g/g.png", "--images", "{w}/photos", expect="either", names="--runs",
     check=exists("g/g.png"))
case("gallery_run_operating_points_garbage", "malformed operating points", "tools/gallery.py",
     "--runs", "{c}/run", "--out", "{c}/g/g.png", "--images", "{w}/photos",
     setup=(*RUNCOPY, garbage(OP)), expect="either", names="operating_points.json")
GR = ("tools/gallery.py", "--out", "{c}/g/g.png", "--renders")
case("gallery_renders_valid", "baseline", *GR, "{c}/raw", setup=RAW, expect="accept",
     check=exists("g/g.png"))
case("gallery_renders_empty", "empty folder", *GR, "{c}/e", setup=mkdir("e"), names="e")
case("gallery_renders_index_garbage", "binary garbage", *GR, "{c}/raw",
     setup=(*RAW, garbage(INDEX0)), names="000000.exr")
case("gallery_renders_scene_missing", "run missing a file", *GR, "{c}/raw",
     setup=(*RAW, remove("raw/scene.json")), names="scene.json")
case("gallery_renders_scene_truncated", "truncated file", *GR, "{c}/raw",
     setup=(*RAW, truncate("raw/scene.json", 0.5)), names="scene.json")
case("gallery_renders_and_runs", "bad option", *GR, "{c}/raw", "--runs", RUN, setup=RAW,
     names="--runs")


# -- tools/choose_operating_points.py, tools/eval_costmap.py, tools/eval_navigation.py: a
# sweep whose datasets are copied into the case folder ({c}/datasets, {c}/raw) when changed
DS = (copy("datasets"), copy("raw"))
DSENV = {"DETECTRON2_DATASETS": "{c}/datasets"}
ANN = "datasets/cpu_demo/annotations"
CO = ("tools/choose_operating_points.py", "{c}/sweep")
case("choose_valid", "baseline", *CO, setup=SWEEP, expect="accept",
     check=exists("sweep/safety_plain/operating_points.json", "sweep/safety_plain/*.png"))
case("choose_sweep_missing", "missing file", "tools/choose_operating_points.py", "{c}/nope",
     names="nope")
case("choose_sweep_empty", "empty folder", "tools/choose_operating_points.py", "{c}/e",
     setup=mkdir("e"), names="e")
case("choose_runs_unknown", "wrong content", *CO, "--runs", "safety_giant", setup=SWEEP,
     names="safety_giant")
case("choose_figure_runs_stray", "wrong content", *CO, "--figure-runs", "type_plain",
     setup=SWEEP, names="type_plain")
case("choose_datasets_missing", "missing file", *CO, "--datasets", "{c}/nodata", setup=SWEEP,
     names="nodata")
case("choose_datasets_is_file", "file for folder", *CO, "--datasets", "{c}/f",
     setup=(*SWEEP, put("f", "x")), names="f")
case("choose_val_json_garbage", "unreadable dataset", *CO, setup=(*SWEEP, *DS,
                                                                  garbage(f"{ANN}/safety_val.json")),
     env=DSENV, names="safety_val.json")
case("choose_val_json_truncated", "truncated file", *CO,
     setup=(*SWEEP, *DS, truncate(f"{ANN}/safety_val.json", 0.5)), env=DSENV,
     names="safety_val.json")
case("choose_val_json_no_images_key", "missing key", *CO,
     setup=(*SWEEP, *DS, edit_json(f"{ANN}/safety_val.json", lambda d: {"categories": []})),
     env=DSENV, names="safety_val.json")
case("choose_val_json_empty_split", "empty folder", *CO,
     setup=(*SWEEP, *DS, edit_json(f"{ANN}/safety_val.json",
                                   lambda d: {**d, "images": [], "annotations": []})),
     env=DSENV, names="safety_val.json")
case("choose_val_image_missing", "run missing a file", *CO,
     setup=(*SWEEP, *DS, lambda c, w: [p.unlink() for p in sorted(
         (c / "raw/images").glob("*.png"))]), env=DSENV, names="png")
case("choose_val_bbox_text", "number vs name", *CO,
     setup=(*SWEEP, *DS, edit_json(f"{ANN}/safety_val.json", lambda d: {
         **d, "annotations": [{**a, "bbox": "wide"} for a in d["annotations"]]})),
     env=DSENV, names="safety_val.json")
case("choose_run_weights_garbage", "binary garbage", *CO,
     setup=(*SWEEP, garbage("sweep/safety_plain/heads/model_final.pth")),
     names="model_final.pth")
case("choose_operating_points_is_folder", "folder for file", *CO,
     setup=(*SWEEP, remove("sweep/safety_plain/operating_points.json"),
            mkdir("sweep/safety_plain/operating_points.json")), names="operating_points.json")

EC = ("tools/eval_costmap.py", "{c}/sweep", "--out", "{c}/t3/t3.tex", "--bootstrap", "0",
      "--max-frames", "1")
case("table3_valid", "baseline", *EC, setup=SWEEP, expect="accept",
     check=exists("t3/t3.tex", "t3/t3.md", "t3/t3.csv"))
case("table3_predictions_missing", "run missing a file", *EC,
     setup=(*SWEEP, remove("sweep/safety_plain/inference/instances_predictions.pth")),
     names="instances_predictions.pth")
case("table3_predictions_garbage", "binary garbage", *EC,
     setup=(*SWEEP, garbage("sweep/safety_plain/inference/instances_predictions.pth")),
     names="instances_predictions.pth")
case("table3_test_json_garbage", "unreadable dataset", *EC,
     setup=(*SWEEP, *DS, garbage(f"{ANN}/safety_test.json")), env=DSENV,
     names="safety_test.json")
case("table3_test_json_list", "mapping vs list", *EC,
     setup=(*SWEEP, *DS, put(f"{ANN}/safety_test.json", "[]")), env=DSENV,
     names="safety_test.json")
case("table3_test_depth_missing", "run missing a file", *EC,
     setup=(*SWEEP, *DS, lambda c, w: [p.unlink() for p in (c / "raw/depth").glob("*.exr")]),
     env=DSENV, names="depth")
case("table3_test_camera_garbage", "binary garbage", *EC,
     setup=(*SWEEP, *DS, lambda c, w: [garbage(f"raw/cameras/{p.name}")(c, w)
                                       for p in (c / "raw/cameras").glob("*.json")]),
     env=DSENV, names="cameras")
case("table3_operating_points_nan", "malformed operating points", *EC,
     setup=(*SWEEP, put("sweep/safety_plain/operating_points.json",
                        '{"thresholds": {"human": NaN}}')), names="operating_points.json")
case("table3_drive_missing", "missing file", *EC, "--drive", "{c}/nodrive", setup=SWEEP,
     names="nodrive")
case("table3_drive_no_sequence", "run missing a file", *EC, "--drive", "{c}/raw",
     setup=(*SWEEP, *RAW), names="raw")
case("table3_drive_sequence_garbage", "binary garbage", *EC, "--drive", SQ,
     setup=(*SWEEP, *SEQ, garbage(SJ)), names="sequence.json")
case("table3_drive_runs_unknown", "wrong content", *EC, "--drive", SQ, "--drive-runs",
     "type_aug", setup=(*SWEEP, *SEQ), names="type_aug")
case("table3_params_garbage", "binary garbage", *EC, "--params", "{c}/p.yaml",
     setup=(*SWEEP, garbage("p.yaml")), names="p.yaml")
case("table3_set_unknown_class", "bad --set", *EC, "--set", "forklift.inflation_radius=2",
     setup=SWEEP, names="forklift")
case("table3_resolution_nan", "NaN/inf", *EC, "--resolution", "nan", setup=SWEEP,
     names="--resolution")
case("table3_resolution_tiny", "huge size", *EC, "--resolution", "1e-6", setup=SWEEP,
     names="resolution")
case("table3_bootstrap_huge", "huge size", *EC[:-4], "--bootstrap", str(10**12),
     "--max-frames", "1", setup=SWEEP, names="--bootstrap", timeout=90)
case("table3_out_is_folder", "folder for file", "tools/eval_costmap.py", "{c}/sweep", "--out",
     "{c}/t3", "--bootstrap", "0", "--max-frames", "1", setup=(*SWEEP, mkdir("t3")),
     names="t3")
case("table3_out_md", "output paths collide", "tools/eval_costmap.py", "{c}/sweep", "--out",
     "{c}/t3/t3.md", "--bootstrap", "0", "--max-frames", "1", setup=SWEEP, names="--out")
case("table3_datasets_missing", "missing file", *EC, "--datasets", "{c}/nodata", setup=SWEEP,
     names="nodata")
case("table3_config_dataset_removed", "unreadable dataset", *EC, setup=SWEEP,
     env={"DETECTRON2_DATASETS": "{c}/nodata"}, names="cpu_demo")

EN = ("tools/eval_navigation.py", "{c}/sweep", "--out", "{c}/t4/t4.tex", "--bootstrap", "0",
      "--max-frames", "1", "--goals", "1")
case("table4_valid", "baseline", *EN, setup=SWEEP, expect="accept",
     check=exists("t4/t4.tex", "t4/t4.csv"))
option_cases("table4", "bad option", EN, (
                         ("goal_range_reversed", ("--goal-range", "9,4"), "--goal-range"),
                         ("goal_range_negative", ("--goal-range=-1,5",), "--goal-range"),
                         ("goal_range_nan", ("--goal-range", "nan,5"), "--goal-range"),
                         ("goal_range_three", ("--goal-range", "1,2,3"), "--goal-range"),
                         ("goal_range_inf", ("--goal-range", "1,inf"), "--goal-range"),
                         ("goals_zero", ("--goals", "0"), "--goals"),
                         ("goals_negative", ("--goals", "-3"), "--goals"),
                         ("planner_nan", ("--planner", "cost_travel_multiplier=nan"),
                          "cost_travel_multiplier"),
                         ("planner_negative", ("--planner", "cost_travel_multiplier=-2"),
                          "cost_travel_multiplier"),
                         ("planner_unknown", ("--planner", "teleport=true"), "teleport"),
                         ("planner_bool_text", ("--planner", "allow_unknown=maybe"),
                          "allow_unknown"),
                         ("planner_no_key", ("--planner", "=2"), "--planner"),
                         ("planner_python_tag",
                          ("--planner",
                           "cost_travel_multiplier=!!python/object/apply:os.getcwd []"),
                          "--planner"),
                         ("score_negative", ("--score-thresh", "-1"), "--score-thresh"),
                         ("max_frames_zero", ("--max-frames", "0"), "--max-frames"),
                         ("seed_negative", ("--seed", "-1"), "--seed"),
                         ("drive_is_file", ("--drive", "{c}/f"), "f")),
             setup=(*SWEEP, put("f", "x")))
case("table4_out_is_folder", "folder for file", *EN[:2], "--out", "{c}/t4", *EN[4:],
     setup=(*SWEEP, mkdir("t4")), names="t4")
case("table4_out_csv_collides", "output paths collide", *EN[:2], "--out", "{c}/t4/t4.csv",
     *EN[4:], setup=SWEEP, names="--out")
case("table4_predictions_truncated", "truncated file", *EN,
     setup=(*SWEEP, truncate("sweep/safety_plain/inference/instances_predictions.pth", 0.5)),
     names="instances_predictions.pth")
case("table4_params_nav2_truncated", "truncated file", *EN, "--params", "{c}/n.yaml",
     setup=(*SWEEP, *N2, truncate("n.yaml", 0.4)), names="n.yaml")

# -- tools/dataset_stats.py, tools/eval_real_photos.py
DSS = ("tools/dataset_stats.py", "{c}/s.csv", "--out", "{c}/o/fig4.png")
case("stats_valid", "baseline", *DSS, setup=copy("datasets/cpu_demo/stats.csv", "s.csv"),
     expect="accept", check=exists("o/fig4.png"))
case("stats_missing", "missing file", *DSS, names="s.csv")
case("stats_empty", "empty file", *DSS, setup=put("s.csv", ""), names="s.csv")
case("stats_garbage", "binary garbage", *DSS, setup=garbage("s.csv"), names="s.csv")
case("stats_wrong_columns", "wrong content", *DSS, setup=put("s.csv", "a,b\n1,2\n"),
     names="s.csv")
case("stats_counts_text", "number vs name", *DSS,
     setup=(copy("datasets/cpu_demo/stats.csv", "s.csv"), lambda c, w: (c / "s.csv").write_text(
         re.sub(r",\d+", ",many", (c / "s.csv").read_text()))), names="s.csv")
case("stats_is_folder", "folder for file", *DSS, setup=mkdir("s.csv"), names="s.csv")
case("stats_out_is_folder", "folder for file", "tools/dataset_stats.py", "{c}/s.csv", "--out",
     "{c}/o", setup=(copy("datasets/cpu_demo/stats.csv", "s.csv"), mkdir("o")), names="o")
case("stats_out_onto_input", "output inside input", "tools/dataset_stats.py", "{c}/s.csv",
     "--out", "{c}/s.csv", setup=copy("datasets/cpu_demo/stats.csv", "s.csv"), names="s.csv")
case("stats_latin1", "wrong encoding", *DSS,
     setup=put("s.csv", "grouping,split,class,instances\nsafety,train,Gerät,3\n".encode(
         "latin-1")), expect="either", names="s.csv")
ERP = ("tools/eval_real_photos.py",)
case("photos_valid", "baseline", *ERP, RUN, "--json", "{c}/o/r.json", expect="accept",
     check=exists("o/r.json"))
case("photos_run_missing", "missing file", *ERP, "{c}/norun", names="norun")
case("photos_run_no_weights", "run missing a file", *ERP, "{c}/run",
     setup=(*RUNCOPY, remove("run/heads/model_final.pth")), names="run")
case("photos_json_is_folder", "folder for file", *ERP, RUN, "--json", "{c}/o",
     setup=mkdir("o"), names="o")
case("photos_operating_points_text", "malformed operating points", *ERP, "{c}/run",
     setup=(*RUNCOPY, put(OP, '{"thresholds": {"human": "low"}}')), names="operating_points")
case("photos_json_onto_results", "output inside input", *ERP, "{c}/run", "--json",
     "{c}/run/results.json", setup=RUNCOPY, names="results.json")

# -- tools/sweep.py: --dry-run and local
SW = ("tools/sweep.py", "--preset", "cpu", "--cluster", "local", "--runs-dir", "{c}/runs")
for nm, extra, named in (("preset_unknown", ("--preset", "huge", "--dry-run"), "huge"),
                         ("preset_empty_folder", ("--preset", "{c}/e", "--dry-run"), "e"),
                         ("preset_folder_garbage_yaml", ("--preset", "{c}/g", "--dry-run"),
                          "g"),
                         ("only_unknown", ("--only", "safety_giant", "--dry-run"),
                          "safety_giant"),
                         ("only_empty", ("--only", ",", "--dry-run"), "--only"),
                         ("seeds_words", ("--seeds", "a,b", "--dry-run"), "--seeds"),
                         ("seeds_empty", ("--seeds", "", "--dry-run"), "--seeds"),
                         ("seeds_negative", ("--seeds=-1", "--dry-run"), "--seeds"),
                         ("seeds_duplicate", ("--seeds", "0,0", "--dry-run"), "--seeds"),
                         ("name_empty", ("--name", "", "--dry-run"), "--name"),
                         ("name_dotdot", ("--name", "..", "--dry-run"), "--name"),
                         ("runs_dir_is_file", ("--runs-dir", "{c}/f", "--dry-run"), "f"),
                         ("gpus_negative", ("--gpus-per-run", "-1", "--dry-run"),
                          "--gpus-per-run"),
                         ("cpus_zero", ("--cpus-per-run", "0", "--dry-run"), "--cpus-per-run"),
                         ("mem_negative", ("--mem-gb", "-4", "--dry-run"), "--mem-gb"),
                         ("mem_nan", ("--mem-gb", "nan", "--dry-run"), "--mem-gb"),
                         ("timeout_zero", ("--timeout-min", "0", "--dry-run"), "--timeout-min"),
                         ("max_parallel_zero", ("--max-parallel", "0", "--dry-run"),
                          "--max-parallel"),
                         ("signal_delay_negative", ("--signal-delay-s", "-5", "--dry-run"),
                          "--signal-delay-s"),
                         ("override_odd", ("--dry-run", "SOLVER.BASE_LR"), "SOLVER.BASE_LR"),
                         ("local_dataset_missing", ("--only", "safety_plain"), "preflight"),
                         ("runs_dir_symlink_loop", ("--runs-dir", "{c}/loop", "--dry-run"),
                          "loop")):
    case(f"sweep_{nm}", "NaN/inf" if "nan" in nm else "sweep option", *SW, *extra,
         setup=(mkdir("e"), put("g/safety_plain.yaml", b"\x00\xff garbage: ["),
                put("f", "x"), symlink("loop", "loop")), names=named,
         env={"DETECTRON2_DATASETS": "{c}/nodata"} if "dataset" in nm else {})
case("sweep_dry_run_valid", "baseline", *SW, "--dry-run", "--only", "safety_plain",
     expect="accept", check=mentions("nothing submitted"))
case("sweep_status_missing", "valid but odd", *SW, "--status", "--name", "none",
     expect="either", names="none")
case("sweep_status_garbage_sweep_json", "binary garbage", *SW, "--status", "--name", "s",
     setup=(garbage("runs/s/sweep.json"), mkdir("runs/s/safety_plain")), expect="either",
     names="sweep.json", check=mentions("sweep.json"))
case("sweep_status_garbage_job_json", "binary garbage", *SW, "--status", "--name", "s",
     setup=(garbage("runs/s/safety_plain/job.json"),), expect="either", names="job.json",
     check=mentions("job.json"))
case("sweep_status_garbage_results", "binary garbage", *SW, "--status", "--name", "s",
     setup=(garbage("runs/s/safety_plain/results.json"),), expect="either",
     names="results.json", check=mentions("results.json"))
case("sweep_unicode_name", "unicode name", *SW, "--dry-run", "--name", "Läufe_ü",
     "--only", "safety_plain", expect="accept", check=mentions("Läufe_ü"))
case("sweep_duplicated_only", "duplicated flag", *SW, "--dry-run", "--only", "safety_plain",
     "--only", "safety_plain", expect="either", names="--only",
     check=mentions("1 runs"))

# -- tools/render_quality.py, tools/show_augmentations.py, tools/pretrain_base.py,
# tools/demo.py: options checked before minutes of work
RQ = ("tools/render_quality.py", "--out", "{c}/rq", "--resolution", "64x48")
option_cases("render_quality", "render option", RQ, (
                         ("samples_words", ("--samples", "a,b"), "--samples"),
                         ("samples_empty", ("--samples", ""), "--samples"),
                         ("samples_zero", ("--samples", "0,16"), "--samples"),
                         ("crop_reversed", ("--crop", "0.5,0.4,0,1"), "--crop"),
                         ("crop_beyond", ("--crop", "2,3,0,1"), "--crop"),
                         ("crop_nan", ("--crop", "nan,0.5,0,1"), "--crop"),
                         ("resolution_zero", ("--resolution", "0x0"), "--resolution"),
                         ("reference_zero", ("--reference", "0"), "--reference"),
                         ("tolerance_nan", ("--tolerance-db", "nan"), "--tolerance-db"),
                         ("threads_negative", ("--threads", "-1"), "--threads"),
                         ("out_is_file", ("--out", "{c}/f"), "f")),
             setup=put("f", "x"), timeout=90)
SA = ("tools/show_augmentations.py", "--config-file", str(REPO / "configs/cpu/safety_aug.yaml"),
      "--out", "{c}/a/aug.png")
option_cases("augmentations", "augmentation option", SA, (
                         ("config_missing", ("--config-file", "{c}/no.yaml"), "no.yaml"),
                         ("config_folder", ("--config-file", "{c}/e"), "e"),
                         ("index_negative", ("--index", "-1"), "--index"),
                         ("index_huge", ("--index", "1000000"), "--index"),
                         ("draws_negative", ("--draws", "-1"), "--draws"),
                         ("columns_zero", ("--columns", "0"), "--columns"),
                         ("out_is_folder", ("--out", "{c}/e"), "e"),
                         ("override_odd", ("RISKMAP.AUGMENT.DROPOUT",),
                          "RISKMAP.AUGMENT.DROPOUT")),
             setup=mkdir("e"))
case("augmentations_valid", "baseline", *SA, "--draws", "1", expect="accept",
     check=exists("a/aug.png"))
PB = ("tools/pretrain_base.py", "--work", "{c}/work", "--out", "{c}/w/base.pth")
option_cases("pretrain", "pretrain option", PB, (("images_zero", ("--images", "0"), "--images"),
                         ("resolution_zero", ("--resolution", "0x0"), "--resolution"),
                         ("resolution_words", ("--resolution", "big"), "--resolution"),
                         ("iterations_negative", ("--iterations", "-1"), "--iterations"),
                         ("lr_nan", ("--lr", "nan"), "--lr"),
                         ("threads_zero", ("--threads", "0"), "--threads"),
                         ("test_images_beyond", ("--images", "4", "--test-images", "10"),
                          "--test-images"),
                         ("out_is_folder", ("--out", "{c}/e"), "e"),
                         ("samples_zero", ("--samples", "0"), "--samples"),
                         ("batch_zero", ("--ims-per-batch", "0"), "--ims-per-batch")),
             setup=mkdir("e"), timeout=90)
DM = ("tools/demo.py", "--out", "{c}/demo", "--images", "8", "--split", "6,0,2", "--width",
      "96", "--height", "54", "--samples", "2")
option_cases("demo", "demo option", DM, (("samples_zero", ("--samples", "0"), "--samples"),
                         ("gallery_images_negative", ("--gallery-images", "-1"),
                          "--gallery-images"),
                         ("cpus_zero", ("--cpus-per-run", "0"), "--cpus-per-run"),
                         ("scenarios_unknown", ("--scenarios", "tornado"), "tornado"),
                         ("height_zero", ("--height", "0"), "--height"),
                         ("split_by_unknown", ("--split-by", "colour"), "--split-by"),
                         ("readme_png_folder", ("--readme-png", "{c}/e"), "e"),
                         ("sequence_frames_huge", ("--sequence-frames", str(10**9)),
                          "--sequence-frames"),
                         ("out_symlink_loop", ("--out", "{c}/loop"), "loop"),
                         ("seed_negative", ("--seed", "-1"), "--seed")),
             setup=(mkdir("e"), symlink("loop", "loop")), timeout=90)

# -- train_net.py: argument-level faults (config keys are another sweep's)
TN = ("train_net.py",)
TCFG = str(REPO / "configs/cpu/safety_plain.yaml")
TOUT = ("OUTPUT_DIR", "{c}/run", "RISKMAP.WANDB.ENABLED", "False")
case("train_no_config_file", "missing option", *TN, *TOUT, names="--config-file")
case("train_config_missing", "missing file", *TN, "--config-file", "{c}/no.yaml", *TOUT,
     names="no.yaml")
case("train_config_folder", "folder for file", *TN, "--config-file", "{c}/e", *TOUT,
     setup=mkdir("e"), names="e")
case("train_config_garbage", "binary garbage", *TN, "--config-file", "{c}/g.yaml", *TOUT,
     setup=garbage("g.yaml"), names="g.yaml")
case("train_config_symlink_loop", "symlink loop", *TN, "--config-file", "{c}/l.yaml", *TOUT,
     setup=symlink("l.yaml", "l.yaml"), names="l.yaml")
case("train_opts_odd", "bad option", *TN, "--config-file", TCFG, *TOUT, "SOLVER.BASE_LR",
     names="SOLVER.BASE_LR")
case("train_num_gpus_zero", "bad number", *TN, "--config-file", TCFG, "--num-gpus", "0",
     *TOUT, expect="either", names="--num-gpus")
case("train_num_gpus_negative", "bad number", *TN, "--config-file", TCFG, "--num-gpus", "-2",
     *TOUT, names="--num-gpus")
case("train_num_machines_zero", "bad number", *TN, "--config-file", TCFG, "--num-machines",
     "0", *TOUT, names="--num-machines")
case("train_machine_rank_beyond", "bad number", *TN, "--config-file", TCFG, "--machine-rank",
     "3", *TOUT, names="--machine-rank")
case("train_dataset_root_missing", "unreadable dataset", *TN, "--config-file", TCFG, *TOUT,
     env={"DETECTRON2_DATASETS": "{c}/nodata"}, names="cpu_demo")
case("train_dataset_root_is_file", "unreadable dataset", *TN, "--config-file", TCFG, *TOUT,
     setup=put("f", "x"), env={"DETECTRON2_DATASETS": "{c}/f"}, names="f")
case("train_dataset_train_json_garbage", "unreadable dataset", *TN, "--config-file", TCFG,
     *TOUT, setup=(*DS, garbage(f"{ANN}/safety_train.json")), env=DSENV,
     names="safety_train.json")
case("train_dataset_train_json_truncated", "unreadable dataset", *TN, "--config-file", TCFG,
     *TOUT, setup=(*DS, truncate(f"{ANN}/safety_train.json", 0.5)), env=DSENV,
     names="safety_train.json")
case("train_dataset_train_json_empty", "unreadable dataset", *TN, "--config-file", TCFG,
     *TOUT, setup=(*DS, put(f"{ANN}/safety_train.json", "")), env=DSENV,
     names="safety_train.json")
case("train_dataset_train_json_folder", "unreadable dataset", *TN, "--config-file", TCFG,
     *TOUT, setup=(*DS, remove(f"{ANN}/safety_train.json"),
                   mkdir(f"{ANN}/safety_train.json")), env=DSENV, names="safety_train.json")
case("train_dataset_images_missing", "unreadable dataset", *TN, "--config-file", TCFG, *TOUT,
     setup=(*DS, remove("raw/images")), env=DSENV, names="images")
case("train_dataset_image_garbage", "unreadable dataset", *TN, "--config-file", TCFG, *TOUT,
     setup=(*DS, lambda c, w: [garbage(f"raw/images/{p.name}")(c, w)
                               for p in (c / "raw/images").glob("*.png")]), env=DSENV,
     names="png", allow=("run", "run/*"))  # found in training: the started run stays
case("train_dataset_no_test_split", "unreadable dataset", *TN, "--config-file", TCFG, *TOUT,
     setup=(*DS, remove(f"{ANN}/safety_test.json")), env=DSENV, names="safety_test")
case("train_eval_only_no_weights", "valid but odd", *TN, "--config-file", TCFG, "--eval-only",
     *TOUT, expect="accept", check=exists("run/results.json"))  # the initial weights' AP
case("train_resume_last_checkpoint_garbage", "binary garbage", *TN, "--config-file", TCFG,
     "--resume", "OUTPUT_DIR", "{c}/run", "RISKMAP.WANDB.ENABLED", "False",
     "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "0.0", "DATALOADER.NUM_WORKERS", "0",
     setup=(garbage("run/heads/last_checkpoint", 64),), expect="accept",
     check=exists("run/results.json"), timeout=300)
case("train_output_dir_symlink_loop", "symlink loop", *TN, "--config-file", TCFG,
     "OUTPUT_DIR", "{c}/loop/run", setup=symlink("loop", "loop"), names="loop")

# -- tools/bench_*.py: argument faults (each must refuse before the work)
for nm, tool, extra, named in (
        ("planner_cells_zero", "bench_planner", ("--cells", "0"), "--cells"),
        ("planner_problems_negative", "bench_planner", ("--problems", "-1"), "--problems"),
        ("planner_resolution_zero", "bench_planner", ("--resolution", "0"), "--resolution"),
        ("planner_json_folder", "bench_planner", ("--problems", "1", "--cells", "20", "--json",
                                                  "{c}/e"), "e"),
        ("coco_images_zero", "bench_coco", ("--images", "0"), "--images"),
        ("coco_width_negative", "bench_coco", ("--images", "2", "--width", "-5"), "--width"),
        ("coco_workers_zero", "bench_coco", ("--images", "2", "--workers", "0"), "--workers"),
        ("costmap_repeat_zero", "bench_costmap", ("--repeat", "0"), "--repeat"),
        ("costmap_scene_unknown", "bench_costmap", ("--scenes", "moon"), "moon"),
        ("fusion_image_zero", "bench_fusion", ("--image", "0x0"), "--image"),
        ("fusion_image_words", "bench_fusion", ("--image", "big"), "--image"),
        ("render_resolution_words", "bench_render", ("--large", "--large-resolution", "big"),
         "--large-resolution"),
        ("train_step_size_zero", "bench_train_step", ("--size", "0x0"), "--size"),
        ("train_step_repeat_zero", "bench_train_step", ("--repeat", "0"), "--repeat"),
        ("augmentation_images_zero", "bench_augmentation", ("--images", "0"), "--images"),
        ("augmentation_config_missing", "bench_augmentation",
         ("--config-file", "{c}/no.yaml"), "no.yaml")):
    case(f"bench_{nm}", "bench option", f"tools/{tool}.py", *extra, setup=mkdir("e"),
         names=named, timeout=60)


# ---------------------------------------------------------------------------- round 2
# Written after round 1's faults were fixed, to measure cases the fixes never saw.

def round2(name, fault, *args, **kw) -> None:
    case(name, fault, *args, round=2, **kw)


round2("costmap_gt_size_tiny", "valid but odd", *GT, "--size", "0.01", "0.01", expect="either",
       setup=RAW, names="size")
round2("costmap_gt_resolution_huge", "huge size", *GT, "--resolution", "1000", expect="either",
       setup=RAW, names="resolution")
round2("costmap_gt_map_beside_the_view", "valid but odd", *GT, "--origin", "500", "500",
       "--size", "3", "3", expect="either", setup=RAW, names="origin")
round2("costmap_gt_human_twice", "duplicated flag", *GT, "--human", "0", "3", "1", "0",
       "--human", "0", "3", "1", "0", expect="accept", setup=RAW,
       check=exists("cm/000000_semantic.pgm"))
round2("costmap_gt_laser_nan_text", "NaN/inf", *GT, "--laser", "{c}/l.csv",
       setup=(*RAW, put("l.csv", "nan,nan\n1,2\n")), expect="either", names="l.csv")
round2("costmap_gt_prev_is_itself", "valid but odd", *GT, "--prev", FRAME_STEM,
       expect="either", setup=RAW, names="--prev")
round2("costmap_params_class_null", "wrong type", *P,
       setup=(*RAW, put("p.yaml", "classes:\n  human: null\n")), expect="either",
       names="p.yaml")
round2("costmap_params_plugins_empty_list", "empty file", *P,
       setup=(*RAW, put("p.yaml", "plugins: []\n")), expect="either", names="p.yaml")
round2("costmap_params_utf16", "wrong encoding", *P,
       setup=(*RAW, put("p.yaml", "inscribed_radius: 0.3\n".encode("utf-16"))),
       names="p.yaml")
round2("costmap_set_class_as_number", "number vs name", *GT, "--set", "social.human_class=3",
       setup=RAW)
round2("costmap_seq_one_frame", "valid but odd", *DRIVE, "--max-frames", "1", expect="accept",
       setup=SEQ, check=exists("fused/fused_semantic.pgm"))
round2("costmap_seq_fps_huge", "huge size", *DRIVE, setup=(*SEQ, edit_json(
    SJ, lambda d: {**d, "fps": 1e12})), expect="either", names="sequence.json")
round2("costmap_seq_camera_file_missing", "run missing a file", *DRIVE,
       setup=(*SEQ, remove("seq/layout_0000/cameras/000004.json")), expect="either",
       names="000004")
round2("costmap_seq_scene_people_missing", "missing key", *DRIVE,
       setup=(*SEQ, edit_json("seq/layout_0000/scene.json",
                              lambda d: {k: v for k, v in d.items() if k != "people"})),
       expect="either", names="scene.json")
round2("costmap_seq_video_gif", "valid but odd", *DRIVE, "--max-frames", "2", "--video",
       "{c}/v.gif", expect="accept", setup=SEQ, check=exists("v.gif"))
round2("costmap_seq_rosbag_empty_folder", "valid but odd", *DRIVE, "--max-frames", "2",
       "--rosbag", "{c}/bag", expect="either", setup=(*SEQ, mkdir("bag")), names="bag")
round2("costmap_bag_unknown_storage", "wrong content", CM, "--from-rosbag", "{c}/bag", "--run",
       RUN, "--out", "{c}/fused",
       setup=put("bag/metadata.yaml", "rosbag2_bagfile_information:\n  version: 5\n  "
                 "storage_identifier: floppy\n  relative_file_paths: [bag_0.flp]\n  "
                 "duration: {nanoseconds: 0}\n  starting_time: {nanoseconds_since_epoch: 0}\n"
                 "  message_count: 0\n  topics_with_message_count: []\n"), names="bag")
round2("build_pass_index_zero", "bad number", *BC,
       setup=(*RAW, edit_json("raw/scene.json", lambda d: {
           **d, "instances": {"0": {"object": "x", "category": "rack"}, **d["instances"]}})),
       names="scene.json", allow=CACHE)
round2("build_cameras_missing", "valid but odd", *BC, "--split", "8,2,2",
       setup=(*RAW, remove("raw/cameras")), expect="accept",
       check=exists("ds/annotations/safety_test.json"))
round2("build_split_all_train", "valid but odd", *BC, "--split", "1,0,0", setup=RAW,
       expect="either", names="--split", allow=CACHE)
round2("build_split_two_fractions", "bad number", *BC, "--split", "0.5,0.5", setup=RAW,
       names="--split")
round2("build_groupings_twice", "duplicated flag", *BC, "--groupings", "safety", "safety",
       "--split", "8,2,2", setup=RAW, expect="either", names="--groupings", allow=CACHE)
round2("build_out_links_to_src", "output inside input", *BC[:4], "{c}/link", "--workers", "1",
       setup=(*RAW, symlink("link", "{c}/raw")), expect="either", names="link", allow=CACHE)
round2("tables_results_null_aps", "valid but odd", *MT,
       setup=(*SWEEP, edit_json(RJ, lambda d: {**d, "bbox": {"AP50": None,
                                                          "per_class_AP50": {}}})),
       expect="either", names="results.json", check=exists("t/t2.tex"))
round2("tables_sweep_json_garbage", "binary garbage", *MT,
       setup=(*SWEEP, garbage("sweep/sweep.json")), expect="either", names="sweep.json",
       check=exists("t/t2.tex"))
round2("tables_out_under_a_file", "file for folder", *MT[:2], "--out", "{c}/f/t2.tex",
       "--bootstrap", "0", setup=(*SWEEP, put("f", "x")), names="f")
round2("curves_iteration_text", "number vs name", *PC,
       setup=(*SWEEP, put(MJ, '{"iteration": "one", "total_loss": 1.0}\n{"iteration": 2}\n')),
       names="metrics.json")
round2("curves_title_unicode", "unicode name", *PC, "--title", "Lernkurven ✓", setup=SWEEP,
       expect="accept", check=exists("p/curves.png"))
round2("export_score_one", "bad number", *EX, "--score-thresh", "1.0", setup=RUNCOPY,
       names="--score-thresh")
round2("gallery_renders_max_images_zero", "bad number", *GR, "{c}/raw", "--max-images", "0",
       setup=RAW, names="--max-images")
round2("gallery_out_jpg", "wrong type", "tools/gallery.py", "--runs", RUN, "--out",
       "{c}/g/g.jpg", "--images", "{w}/photos", names="g.jpg")
round2("choose_figure_runs_none", "valid but odd", *CO, "--figure-runs", setup=SWEEP,
       expect="accept", check=exists("sweep/safety_plain/operating_points.json"))
round2("choose_no_val_json", "run missing a file", *CO,
       setup=(*SWEEP, *DS, remove(f"{ANN}/safety_val.json")), env=DSENV, names="val")
round2("table3_score_zero", "valid but odd", *EC, "--score-thresh", "0", setup=SWEEP,
       expect="accept", check=exists("t3/t3.tex"))
round2("table4_goal_range_zero", "bad number", *EN, "--goal-range", "0,0", setup=SWEEP,
       names="--goal-range")
round2("table4_goals_huge", "huge size", *EN[:-1], str(10**9), setup=SWEEP, names="--goals",
       timeout=90)
round2("sweep_two_seeds", "valid but odd", *SW, "--dry-run", "--only", "safety_plain",
       "--seeds", "0,1", expect="accept", check=mentions("safety_plain_s1"))
round2("render_min_objects_negative", "render option", *RD_, "--min-objects", "-1",
       names="--min-objects", timeout=90)
round2("render_samples_huge", "huge size", *RD_, "--samples", str(10**9), expect="either",
       names="--samples", timeout=90)
round2("render_fps_huge", "huge size", *RD_, "--sequence", "--fps", "1e12", expect="either",
       names="--fps", timeout=90)
round2("stats_negative_counts", "bad number", *DSS,
       setup=put("s.csv", "class,train,val,test\nrack,-3,1,1\n"), names="s.csv")
round2("reevaluate_nms_zero", "valid but odd", *RE, "--nms", "0", setup=RUNCOPY,
       expect="accept")
round2("augmentations_index_in_split", "valid but odd", *SA, "--index", "5", "--draws", "1",
       expect="accept", check=exists("a/aug.png"))
round2("photos_json_unicode", "unicode name", *ERP, RUN, "--json", "{c}/Ergebnis ü.json",
       expect="accept", check=exists("Ergebnis ü.json"))
round2("train_output_dir_empty", "bad option", *TN, "--config-file", TCFG, "OUTPUT_DIR", "",
       "RISKMAP.WANDB.ENABLED", "False", names="OUTPUT_DIR")


# ---------------------------------------------------------------------------- round 3
# Written after round 2's faults were fixed: again cases no fix has seen.

def round3(name, fault, *args, **kw) -> None:
    case(name, fault, *args, round=3, **kw)


def jpeg(rel: str, src: str, mode: str = "RGB") -> Setup:
    """``{w}/src`` saved as a JPEG at ``{c}/rel`` (``mode`` CMYK: a print-shop JPEG)."""
    return lambda c, w: Image.open(w / src).convert(mode).save(_fresh(c / rel), "JPEG")


round3("costmap_gt_parent_folder", "valid but odd", CM, "--ground-truth", "{c}/r", "--stem",
       FRAME_STEM, "--out", "{c}/cm", setup=copy("raw", "r/layout_0000"), expect="accept",
       check=exists("cm/000000_semantic.pgm"))
round3("costmap_gt_stem_in_two_layouts", "duplicated flag", CM, "--ground-truth", "{c}/r",
       "--stem", FRAME_STEM, "--out", "{c}/cm",
       setup=(copy("raw", "r/layout_0000"), copy("raw", "r/layout_0001")), names="several")
round3("costmap_gt_stem_empty", "bad name", CM, "--ground-truth", GT_RAW, "--stem", "",
       "--out", "{c}/cm", setup=RAW, names="--stem")
round3("costmap_gt_name_with_space", "unicode name", *GT, "--name", "map one", setup=RAW,
       expect="accept", check=exists("cm/map one_semantic.pgm"))
round3("costmap_gt_out_deep_new", "valid but odd", *GT[:-1], "{c}/a/b/c/Ω", setup=RAW,
       expect="accept", check=exists("a/b/c/Ω/000000_classic.pgm"))
round3("costmap_params_json_file", "valid but odd", *GT, "--params", "{c}/p.json",
       setup=(*RAW, copy("params.yaml", "p.json")), expect="accept",
       check=exists("cm/000000_semantic.pgm"))
round3("costmap_params_radius_beyond_limit", "huge size", *P,
       setup=(*RAW, put("p.yaml", "classes:\n  human:\n    inflation_radius: 1.0e+9\n")),
       names="p.yaml")
round3("costmap_set_keepout_two_corners", "wrong size", *GT, "--set",
       "plugins=obstacle,inflation,social,keepout,unknown", "--set",
       "keepout.polygons=[[[0,0],[1,0]]]", setup=RAW, names="polygons")
round3("costmap_set_then_bad", "duplicated flag", *GT, "--set", "human.inflation_radius=2.5",
       "--set", "human.inflation_radius=abc", setup=RAW, names="inflation_radius")
round3("costmap_origin_at_the_limit", "valid but odd", *GT, "--origin", "-10000", "-10000",
       "--size", "5", "5", setup=RAW, expect="either", names="origin")
round3("costmap_run_score_zero", "valid but odd", *RUNF, "--score-thresh", "0",
       expect="accept", check=exists("cm/000000_semantic.pgm"))
round3("costmap_run_jpeg_image", "valid but odd", CM, "--run", RUN, "--image", "{c}/i.jpg",
       *FR[2:], "--out", "{c}/cm", setup=jpeg("i.jpg", IMG0), expect="accept",
       check=exists("cm/i_semantic.pgm"))
round3("costmap_run_cmyk_jpeg", "valid but odd", CM, "--run", RUN, "--image", "{c}/i.jpg",
       *FR[2:], "--out", "{c}/cm", setup=jpeg("i.jpg", IMG0, "CMYK"), expect="either",
       names="i.jpg")
round3("costmap_run_depth_z_channel", "valid but odd", *RD, "{c}/d.exr",
       setup=exr("d.exr", {"Z": np.full((96, 96), 3.0, np.float32)}), expect="accept",
       check=exists("cm/000000_semantic.pgm"))
round3("costmap_run_depth_float64_npy", "valid but odd", *RD, "{c}/d.npy",
       setup=npy("d.npy", np.full((96, 96), 3.0, np.float64)), expect="accept",
       check=exists("cm/000000_semantic.pgm"))
round3("costmap_run_camera_extra_keys", "unknown key", CM, "--run", RUN, *FR[:4], "--camera",
       "{c}/cam.json", "--out", "{c}/cm",
       setup=(copy(CAM0, "cam.json"), edit_json("cam.json", lambda d: {**d, "lens": "wide"})),
       expect="either", names="cam.json")
round3("costmap_run_prev_frame_twice", "duplicated flag", *RUNF, "--prev-frame",
       "{w}/" + IMG0, "{w}/" + DEPTH0, "{w}/" + CAM0, "--prev-frame", "{w}/" + IMG0,
       "{w}/" + DEPTH0, "{w}/" + CAM0, expect="accept", check=exists("cm/000000_semantic.pgm"))
round3("costmap_seq_rolling", "valid but odd", *DRIVE, "--rolling", "--size", "4", "4",
       "--max-frames", "3", setup=SEQ, expect="accept", check=exists("fused/fused_semantic.pgm"))
round3("costmap_seq_strip_count_beyond", "valid but odd", *DRIVE, "--strip", "{c}/s.png",
       "--strip-count", "100", setup=SEQ, expect="either", names="--strip-count")
round3("costmap_seq_index_garbage", "binary garbage", *DRIVE,
       setup=(*SEQ, garbage("seq/layout_0000/index/000007.exr")), names="000007.exr")
round3("costmap_seq_export_16uc1", "valid but odd", *DRIVE, "--max-frames", "2",
       "--export-rosbag", "{c}/bag", "--depth-encoding", "16UC1", setup=SEQ, expect="accept",
       check=exists("bag/metadata.yaml"))
round3("costmap_seq_scene_garbage", "binary garbage", *DRIVE,
       setup=(*SEQ, garbage("seq/layout_0000/scene.json")), names="scene.json")
round3("build_two_layouts", "valid but odd", "tools/build_coco.py", "--src", "{c}/r", "--out",
       "{c}/ds", "--workers", "1", "--split-by", "layout", "--split", "1,0,1",
       setup=(copy("raw", "r/layout_0000"), lambda c, w: write_raw_dataset(
           c / "r" / "layout_0001", 3, 96, 96, seed=1, first_stem=100)),
       expect="accept", check=exists("ds/annotations/safety_test.json"))
round3("build_min_area_zero", "valid but odd", *BC, "--min-area", "0", "--split", "8,2,2",
       setup=RAW, expect="accept", check=exists("ds/annotations/type_val.json"))
round3("build_index_beyond_float32", "huge size", *BC,
       setup=(*RAW, exr(INDEX0, {"index": np.full((96, 96), 3.0e7, np.float32)})),
       names="000000.exr", allow=CACHE)
round3("build_scene_extra_keys", "unknown key", *BC, "--split", "8,2,2",
       setup=(*RAW, edit_json("raw/scene.json", lambda d: {**d, "lights": [1, 2]})),
       expect="accept", check=exists("ds/annotations/safety_train.json"))
round3("build_workers_two", "valid but odd", *BC[:-1], "2", "--split", "8,2,2", setup=RAW,
       expect="accept", check=exists("ds/annotations/individual_train.json"))
round3("build_scene_empty_instances", "empty file", *BC,
       setup=(*RAW, put_json("raw/scene.json", {"instances": {}})), names="scene.json",
       allow=CACHE)
round3("tables_task_segm", "valid but odd", *MT, "--task", "segm", setup=SWEEP,
       expect="accept", check=exists("t/t2.tex"))
round3("tables_fragment", "valid but odd", *MT, "--fragment", setup=SWEEP, expect="accept",
       check=exists("t/t2.tex"))
round3("tables_segm_missing", "missing key", *MT, "--task", "segm",
       setup=(*SWEEP, edit_json(RJ, lambda d: {k: v for k, v in d.items() if k != "segm"})),
       expect="either", names="results.json", check=exists("t/t2.tex"))
round3("tables_seed_run_garbage", "binary garbage", *MT,
       setup=(*SWEEP, garbage("sweep/safety_plain_s1/results.json")), expect="either",
       names="safety_plain_s1", check=mentions("safety_plain_s1"))
round3("curves_csv_elsewhere", "valid but odd", *PC, "--csv", "{c}/q/pts.csv", setup=SWEEP,
       expect="accept", check=exists("q/pts.csv"))
round3("curves_metrics_empty", "empty file", *PC, setup=(*SWEEP, put(MJ, "")),
       expect="either", names="metrics.json")
round3("gallery_cmyk_jpeg", "valid but odd", *GA, "{c}/ph", setup=jpeg("ph/c.jpg", IMG0,
                                                                      "CMYK"),
       expect="either", names="c.jpg", check=exists("g/g.png"))
round3("gallery_cell_width_minimum", "valid but odd", *GA, "{w}/photos", "--cell-width", "16",
       expect="accept", check=exists("g/g.png"))
round3("export_suffix_of_another_format", "valid but odd", *EX[:2], "--out", "{c}/e/m.onnx",
       setup=RUNCOPY, expect="either", names="--out", timeout=300)
round3("reevaluate_run_twice", "duplicated flag", *RE, "{c}/run", setup=RUNCOPY,
       expect="accept")
round3("choose_runs_twice", "duplicated flag", *CO, "--runs", "safety_plain", "safety_plain",
       setup=SWEEP, expect="either", names="--runs",
       check=exists("sweep/safety_plain/operating_points.json"))
round3("table3_max_frames_beyond", "valid but odd", *EC[:-1], "1000", setup=SWEEP,
       expect="accept", check=exists("t3/t3.tex"))
round3("table3_with_drive", "valid but odd", *EC, "--drive", SQ, setup=(*SWEEP, *SEQ),
       expect="accept", check=exists("t3/t3.md"), timeout=240)
round3("table4_drive_only", "valid but odd", *EN, "--no-test-frames", "--drive", SQ,
       setup=(*SWEEP, *SEQ), expect="either", names="drive", timeout=240)
round3("table4_planner_no_unknown", "valid but odd", *EN, "--planner", "allow_unknown=false",
       setup=SWEEP, expect="accept", check=exists("t4/t4.tex"))
round3("sweep_preset_cpu_long", "valid but odd", *SW, "--preset", "cpu-long", "--dry-run",
       "--only", "safety_plain", expect="either", names="preflight",
       check=mentions("nothing submitted"))
round3("sweep_status_of_a_file", "file for folder", *SW, "--status", "--name", "f",
       setup=put("runs/f", "x"), names="f")
round3("sweep_name_with_space", "unicode name", *SW, "--dry-run", "--name", "two words",
       "--only", "safety_plain", expect="either", names="--name",
       check=mentions("two words"))
round3("render_scene_empty_file", "empty file", *RD_, "--scene", "{c}/s.blend",
       setup=put("s.blend", b""), names="s.blend", timeout=90)
round3("render_camera_mesh_without_scene", "render option", *RD_, "--camera-mesh", "Cam",
       expect="either", names="--camera-mesh", timeout=90)
round3("render_out_under_a_file", "file for folder", *RD_[:2], "{c}/f/r", *RD_[3:],
       setup=put("f", "x"), names="f", timeout=90)
round3("stats_extra_columns", "valid but odd", *DSS,
       setup=put("s.csv", "class,train,val,test,note\nrack,3,1,1,x\n"), expect="accept",
       check=exists("o/fig4.png"))
round3("train_datasets_without_annotations", "unreadable dataset", *TN, "--config-file", TCFG,
       *TOUT, setup=mkdir("data/cpu_demo"), env={"DETECTRON2_DATASETS": "{c}/data"},
       names="cpu_demo")


if __name__ == "__main__":
    sys.exit(main())
