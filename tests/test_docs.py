"""The README and the manuals in docs/ stay true to the code.

Every documented command line that runs a project CLI (``python tools/<x>.py ...``,
``python train_net.py ...``, in ``` blocks with backslash continuations or in inline `code`
spans) names a tool that exists, whose ``--help`` exits 0 and lists every ``--option`` the
line uses. Relative links and anchors resolve, repository paths and ``riskmap.*`` modules
named in the text exist, and the README stays short and links to each manual.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from docs_commands import (
    FENCE,
    INLINE,
    Command,
    cli_commands,
    code_pieces,
    find_commands,
    option_values,
    rel,
    split_fences,
)
from inprocess import REPO, run_python

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
MANUALS = ("dataset", "rendering", "training", "sweep", "reports", "costmap", "benchmarks")
README_MAX_LINES = 150
HELP_TIMEOUT_S = 600  # detectron2 imports on a loaded 2-core machine take a while

LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
IN_REPO = re.compile(r"(?<![\w/.-])((?:riskmap|tools|tests|configs|weights|docs|\.ci)/[\w./-]*)")
MODULE = re.compile(r"(?<![\w./-])riskmap(?:\.[A-Za-z_]\w*)+")


def _help(tool: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``python <tool> --help``."""
    env = dict(os.environ)  # riskmap itself comes from the editable install (pip install -e .)
    env.setdefault("MPLBACKEND", "Agg")
    try:
        r = run_python(tool, "--help", env=env, timeout=HELP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return -1, "", f"--help did not finish within {HELP_TIMEOUT_S} s"
    return r.returncode, r.stdout, r.stderr


def check_commands(commands: list[Command], helps: dict[str, tuple[int, str]]) -> list[str]:
    """Problems of documented commands, each naming the doc file and line."""
    problems = []
    for c in commands:
        if not (REPO / c.tool).is_file():
            problems.append(f"{c.where}: {c.tool} does not exist")
            continue
        rc, out = helps[c.tool]
        if rc != 0:
            problems.append(f"{c.where}: {c.tool} --help exited {rc}:\n{out[-2000:]}")
            continue
        for opt in c.options():
            if not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", out):
                problems.append(f"{c.where}: {c.tool} has no option {opt} (not in its --help)")
    return problems


ALL_COMMANDS = [c for doc in DOCS for c in find_commands(doc)]


_HELPS: dict[str, tuple[int, str, str]] = {}
CLIS = sorted({rel(p) for p in (REPO / "tools").glob("*.py")} | {"train_net.py"})


def _run_helps(tools) -> dict[str, tuple[int, str, str]]:
    """``--help`` of the tools, each once per session, one process per core at a time."""
    todo = sorted({t for t in tools if t not in _HELPS and (REPO / t).is_file()})
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1)) as pool:
        _HELPS.update(zip(todo, pool.map(_help, todo)))
    return _HELPS


def helps_for(commands: list[Command]) -> dict[str, tuple[int, str]]:
    """(exit code, stdout + stderr) of ``--help`` of the tools the commands run."""
    runs = _run_helps(c.tool for c in commands)
    return {tool: (rc, out + err) for tool, (rc, out, err) in runs.items()}


@pytest.mark.parametrize("doc", DOCS, ids=rel)
def test_documented_commands_match_the_tools(doc):
    commands = find_commands(doc)
    problems = check_commands(commands, helps_for(commands))
    assert not problems, "\n".join(problems)


def test_every_cli_is_documented():
    documented = {c.tool for c in ALL_COMMANDS}
    assert set(CLIS) - documented == set(), "CLIs without a documented command line"


def test_every_cli_help_is_free_of_warnings():
    """Each entry point filters the third-party warnings before its heavy imports."""
    runs = _run_helps(CLIS)
    problems = []
    for tool in CLIS:
        rc, _, err = runs[tool]
        warned = [line for line in err.splitlines() if "Warning" in line]
        if rc != 0 or warned:
            problems.append(f"{tool} --help exited {rc}: " + ("\n".join(warned) or err[-2000:]))
    assert not problems, "\n".join(problems)


SAMPLE = """\
Some text with `python tools/sweep.py --name x --dry-run SOLVER.BASE_LR 0.01 --not-an-option`
and a span that wraps: `python tools/build_coco.py --src a
--out b`, and `tools/reevaluate.py <run> --write`.

```bash
python tools/render_dataset.py --out raw \\
    --num-images 10 --yaw=-180,180   # a comment --ignored
.venv/bin/python tools/demo.py -- --after-dashes
python train_net.py --config-file c.yaml OUTPUT_DIR runs/try --late
sbatch --wrap "python tools/render_dataset.py ... --shard auto"
```
"""


def test_parser_finds_commands_and_their_options(tmp_path):
    doc = tmp_path / "sample.md"
    got = [(c.line, c.tool, c.options()) for c in find_commands(doc, SAMPLE)]
    assert got == [
        (1, "tools/sweep.py", ["--name", "--dry-run"]),
        (2, "tools/build_coco.py", ["--src", "--out"]),
        (3, "tools/reevaluate.py", ["--write"]),
        (6, "tools/render_dataset.py", ["--out", "--num-images", "--yaw"]),
        (8, "tools/demo.py", []),
        (9, "train_net.py", ["--config-file"]),
        (10, "tools/render_dataset.py", ["--shard"]),
    ]


def test_check_names_file_and_line_of_a_bogus_option(tmp_path):
    doc = tmp_path / "sample.md"
    text = ("x\n\n```\npython tools/sweep.py --name a \\\n  --no-such-option\n```\n"
            "`python tools/no_such_tool.py --x`\n")
    cmds = find_commands(doc, text)
    helps = {"tools/sweep.py": (0, "usage: sweep.py [-h] [--name NAME]")}
    problems = check_commands(cmds, helps)
    assert problems == [
        f"{doc}:4: tools/sweep.py has no option --no-such-option (not in its --help)",
        f"{doc}:7: tools/no_such_tool.py does not exist",
    ]
    assert check_commands(cmds[:1], {"tools/sweep.py": (1, "Traceback")})[0].startswith(
        f"{doc}:4: tools/sweep.py --help exited 1")


def test_readme_is_short_and_links_every_manual():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_MAX_LINES
    targets = {t.split("#")[0] for t in LINK.findall(_without_code(text))}
    missing = [m for m in MANUALS if f"docs/{m}.md" not in targets]
    assert not missing, f"README.md does not link to docs/ manuals {missing}"


def test_every_manual_links_back_to_the_readme():
    for m in MANUALS:
        text = (REPO / "docs" / f"{m}.md").read_text(encoding="utf-8")
        assert "](../README.md" in text, f"docs/{m}.md has no link back to README.md"


def _without_code(text: str) -> str:
    """The text with fenced blocks blanked and inline code spans removed (lines kept)."""
    lines, inside = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            inside = not inside
            lines.append("")
        else:
            lines.append("" if inside else line)
    return INLINE.sub(lambda m: "\n" * m.group(0).count("\n"), "\n".join(lines))


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    heading = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    """Anchors of a Markdown file's headings; repeated headings get -1, -2 ... as on GitHub."""
    anchors, counts = set(), {}
    for _, line in split_fences(path.read_text(encoding="utf-8"))[1]:
        m = HEADING.match(line)
        if m:
            slug = _slug(m.group(2))
            n = counts.get(slug, 0)
            counts[slug] = n + 1
            anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


@pytest.mark.parametrize("doc", DOCS, ids=rel)
def test_relative_links_resolve(doc):
    problems = []
    for number, line in enumerate(_without_code(doc.read_text(encoding="utf-8")).splitlines(), 1):
        for target in LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            dest = (doc.parent / path).resolve() if path else doc
            if not dest.exists():
                problems.append(f"{rel(doc)}:{number}: {target}: {rel(dest)} does not exist")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                problems.append(f"{rel(doc)}:{number}: {target}: no heading #{anchor} "
                                f"in {rel(dest)}")
    assert not problems, "\n".join(problems)


def _module_ok(dotted: str) -> bool:
    """riskmap.a.b[.attr]: the longest module prefix exists and defines the next name."""
    parts = dotted.split(".")
    base = REPO
    source = None
    for i, part in enumerate(parts):
        pkg, mod = base / part, base / f"{part}.py"
        if (pkg / "__init__.py").is_file():
            base, source = pkg, (pkg / "__init__.py").read_text(encoding="utf-8")
        elif mod.is_file():
            source = mod.read_text(encoding="utf-8")
            rest = parts[i + 1:]
            return not rest or re.search(rf"\b{re.escape(rest[0])}\b", source) is not None
        else:
            return i > 1 and re.search(rf"\b{re.escape(part)}\b", source or "") is not None
    return True


@pytest.mark.parametrize("doc", DOCS, ids=rel)
def test_named_paths_and_modules_exist(doc):
    """Repository paths in code (spans and blocks) exist; riskmap.* names are modules or names."""
    text = doc.read_text(encoding="utf-8")
    problems = []
    code, spans = code_pieces(text)
    for number, piece in code + spans:
        for m in IN_REPO.finditer(piece):
            if piece[m.end():m.end() + 1] in ("*", "<", "{"):  # a pattern: tools/bench_*.py
                continue
            path = m.group(1).rstrip(".")
            if not (REPO / path).exists():
                problems.append(f"{rel(doc)}:{number}: {path} does not exist")
    for number, line in enumerate(text.splitlines(), 1):
        for m in MODULE.finditer(line):
            if not _module_ok(m.group(0)):
                problems.append(f"{rel(doc)}:{number}: {m.group(0)} is not a riskmap module "
                                f"or name")
    assert not problems, "\n".join(sorted(set(problems)))


# --help: examples keep their line breaks, defaults are shown, no path of this machine.
HELP_CLIS = ("tools/render_dataset.py", "tools/build_coco.py", "tools/gallery.py",
             "tools/sweep.py", "tools/show_augmentations.py", "tools/reevaluate.py",
             "train_net.py", "tools/bench_train_step.py", "tools/bench_coco.py")
# Options whose default a new user looked for in --help and did not find (issue 23).
DEFAULTS_SHOWN = {
    "tools/render_dataset.py": ("--num-images", "--resolution", "--samples", "--seed"),
    "tools/gallery.py": ("--score-thresh", "--cell-width"),
    "tools/sweep.py": ("--cpus-per-run", "--mem-gb", "--timeout-min"),
    "tools/show_augmentations.py": ("--draws", "--columns"),
    "tools/bench_train_step.py": ("--size", "--freeze-at", "--repeat"),
    "train_net.py": ("--num-gpus",),
}
EXAMPLE = re.compile(r"^\s*(?:\S*python[\d.]*\s+)?(?:tools/[\w-]+|train_net)\.py\b")


def _docstring_source_lines(tool: str) -> list[str]:
    """The module docstring of a CLI as written in its file (``\\\\`` read as one backslash),
    so a backslash-newline that Python would join is still seen as a line break."""
    text = (REPO / tool).read_text(encoding="utf-8")
    start = text.index('"""') + 3
    return text[start:text.index('"""', start)].replace("\\\\", "\\").splitlines()


def _option_help(help_text: str, option: str) -> str:
    """The help entry of ``option`` (below ``options:``): its line and the indented lines after
    it."""
    lines = help_text.split("\noptions:\n", 1)[-1].splitlines()
    for i, line in enumerate(lines):
        if re.match(rf"^  {re.escape(option)}(?![\w-])", line):  # argparse's indent
            block = [line]
            for nxt in lines[i + 1:]:
                if not nxt.strip() or re.match(r"^\s{1,4}-", nxt) or not nxt.startswith(" "):
                    break
                block.append(nxt)
            return " ".join(block)
    raise AssertionError(f"{option} not in the --help")


def test_help_examples_keep_their_line_breaks():
    runs = _run_helps(HELP_CLIS)
    problems = []
    for tool in HELP_CLIS:
        rc, out, err = runs[tool]
        assert rc == 0, f"{tool} --help exited {rc}: {err[-2000:]}"
        shown = {line.rstrip() for line in out.splitlines()}
        doc = _docstring_source_lines(tool)
        examples = [i for i, line in enumerate(doc) if EXAMPLE.match(line)]
        if not examples:
            problems.append(f"{tool}: no example command line in its docstring")
        if not any(EXAMPLE.match(line) for line in out.splitlines()):
            problems.append(f"{tool} --help shows no example command line")
        for i in examples:
            j = i
            while doc[j].rstrip().endswith("\\") and j + 1 < len(doc):
                j += 1
            for line in doc[i:j + 1]:
                if line.rstrip() not in shown:
                    problems.append(f"{tool} --help does not show the example line {line!r}")
    assert not problems, "\n".join(problems)


def test_help_shows_the_defaults():
    runs = _run_helps(DEFAULTS_SHOWN)
    problems = [f"{tool} --help: {opt} does not state its default"
                for tool, options in DEFAULTS_SHOWN.items() for opt in options
                if "default" not in _option_help(runs[tool][1], opt)]
    assert not problems, "\n".join(problems)


def test_help_shows_no_path_of_this_machine():
    """The tools run here by absolute path; detectron2's stock epilog printed it."""
    runs = _run_helps(HELP_CLIS)
    leaks = [tool for tool in HELP_CLIS if str(REPO) in runs[tool][1] + runs[tool][2]]
    assert not leaks, f"--help shows {REPO}: {leaks}"


def test_train_net_help_lists_every_riskmap_key():
    from detectron2.config import CfgNode, get_cfg

    from riskmap.config import add_riskmap_config

    def keys(node, prefix):
        for k, v in node.items():
            yield from keys(v, f"{prefix}.{k}") if isinstance(v, CfgNode) else [f"{prefix}.{k}"]

    out = _run_helps(["train_net.py"])["train_net.py"][1]
    assert "docs/training.md" in out
    missing = [k for k in keys(add_riskmap_config(get_cfg()).RISKMAP, "RISKMAP")
               if not re.search(rf"^\s+{re.escape(k)}\s", out, re.M)]
    assert not missing, f"train_net.py --help does not list {missing}"


# Statements of the README and the manuals that the code decides.
def test_readme_renders_the_sequence_at_the_cpu_settings_of_rendering_md():
    """README step 5 once rendered at the defaults (1280x720, 600 samples: about 37 CPU-hours)."""
    manual = [c for c in cli_commands("docs/rendering.md", "tools/render_dataset.py")
              if "--sequence" in c.args]
    readme = [c for c in cli_commands("README.md", "tools/render_dataset.py")
              if "--sequence" in c.args]
    assert manual and readme
    for c in readme:
        for opt in ("--resolution", "--samples"):
            assert option_values(c, opt) == option_values(manual[0], opt), f"{c.where}: {opt}"


def _demo_gallery_call() -> dict[str, object]:
    """The keyword arguments of the demo's ``make_gallery`` call (riskmap/experiments/demo.py),
    settings taken from the defaults of ``DemoSettings``; ``max_images`` from its image list's
    ``limit``."""
    tree = ast.parse((REPO / "riskmap" / "experiments" / "demo.py").read_text(encoding="utf-8"))
    settings = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and node.name == "DemoSettings":
            settings = {s.target.id: s.value.value for s in node.body
                        if isinstance(s, ast.AnnAssign) and isinstance(s.value, ast.Constant)}

    def value(v):
        return settings[v.attr] if isinstance(v, ast.Attribute) else ast.literal_eval(v)

    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "attr", None) == "make_gallery"]
    assert len(calls) == 1, "the demo has one model gallery"
    call = calls[0]
    out = {k.arg: value(k.value) for k in call.keywords}
    out["max_images"] = next(value(k.value) for k in call.args[0].keywords if k.arg == "limit")
    return out


def test_readme_gallery_commands_draw_the_demos_figure():
    from riskmap.classes import load_class_table

    demo = _demo_gallery_call()
    commands = [c for c in cli_commands("README.md", "tools/gallery.py") if "--images" in c.args]
    ours = [c for c in commands if any(a.startswith("runs/demo/") for a in c.args)]
    assert ours, "README.md shows no gallery command of the demo's runs"
    for c in commands:  # the demo's layout: the plain input image first
        assert ("--input-column" in c.args) == demo["input_column"], c.where
    for c in ours:
        assert float(option_values(c, "--score-thresh")[0]) == demo["score_thresh"], c.where
        assert int(option_values(c, "--cell-width")[0]) == demo["cell_width"], c.where
        assert int(option_values(c, "--max-images")[0]) == demo["max_images"], c.where
        assert option_values(c, "--runs") == [f"runs/demo/{g}_aug"
                                              for g in load_class_table().names]


def test_manuals_state_the_presets_input_size_and_seed():
    from riskmap.config import load_config

    table = (REPO / "docs" / "training.md").read_text(encoding="utf-8")
    seeds = set()
    for preset, folder in (("paper", "configs"), ("cpu", "configs/cpu"),
                           ("cpu-long", "configs/cpu_long")):
        cfg = load_config(str(REPO / folder / "safety_plain.yaml"))
        seeds.add(cfg.SEED)
        row = re.search(rf"^\| {re.escape(preset)}\b.*$", table, re.M).group(0)
        sizes = set(re.findall(r"(\d+) px", row))
        if preset != "paper":  # the paper's row gives its images as 1280×720
            assert sizes == {str(max(cfg.INPUT.MIN_SIZE_TRAIN))}, f"training.md, {preset}: {row}"
    assert seeds == {0}
    sweep = (REPO / "docs" / "sweep.md").read_text(encoding="utf-8")
    bullet = sweep[sweep.index("- `--seeds"):].split("\n- ", 1)[0]
    assert "`SEED: 0`" in bullet and "random" not in bullet, bullet
