"""The command lines of the README and the manuals, as tests/test_docs.py checks them against
the tools and tests/test_readme_commands.py runs them.

:func:`find_commands`: every invocation of a project CLI (``python tools/<x>.py ...``,
``python train_net.py ...``) in ``` blocks (backslash continuations joined, shell comments
dropped) and in inline `code` spans. :func:`shell_commands`: every shell command a reader
would type, whatever the program (``make demo``, ``wandb sync ...``, ``pip install -e .``,
a span of options to add to the command before it).
"""

from __future__ import annotations

import re
import shlex
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from inprocess import REPO

FENCE = re.compile(r"^\s*(```|~~~)")
INLINE = re.compile(r"(`+)(.+?)\1", re.S)
# A project CLI, optionally after an interpreter: python, python3, .venv/bin/python, "python ...
TOOL = re.compile(r"(?:(?<=\s)|^)(?:\S*python[\d.]*\s+)?"
                  r"(?P<tool>(?:\./)?(?:tools/[\w-]+|train_net)\.py)(?![\w/.-])")
# detectron2 KEY VALUE overrides: SOLVER.BASE_LR, RISKMAP.WANDB.ENABLED, OUTPUT_DIR, SEED
OVERRIDE = re.compile(r"^[A-Z][A-Z0-9]*(?:[._][A-Z0-9]+)+$|^SEED$")
OPTION = re.compile(r"^(--[A-Za-z][\w-]*)")
SHELL_SEPARATORS = {"&&", "||", ";", "|", "&", ">", ">>", "2>", "2>&1"}
SHELL_FENCES = ("bash", "sh", "shell")
ASSIGNMENT = re.compile(r"^[A-Za-z_]\w*=")
PYTHON = re.compile(r"^\S*python[\d.]*$")


@dataclass(frozen=True)
class Command:
    """One documented invocation of a project CLI."""

    doc: Path
    line: int
    tool: str  # path relative to the repository root, e.g. tools/sweep.py
    args: tuple[str, ...]

    @property
    def where(self) -> str:
        return f"{rel(self.doc)}:{self.line}"

    def options(self) -> list[str]:
        """``--options`` of the line, up to a lone ``--`` or the first KEY VALUE override."""
        found = []
        for arg in self.args:
            if arg == "--" or OVERRIDE.match(arg):
                break
            m = OPTION.match(arg)
            if m:
                found.append(m.group(1))
        return found


def rel(path: Path) -> str:
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)


def split_fences(text: str) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """(line number, line) pairs of fenced code and of everything else."""
    code, prose, inside = [], [], False
    for number, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            inside = not inside
            continue
        (code if inside else prose).append((number, line))
    return code, prose


def _tokens(rest: str) -> list[str]:
    try:
        tokens = shlex.split(rest)
    except ValueError:  # e.g. the closing quote of sbatch --wrap "python tools/..."
        tokens = rest.replace('"', " ").replace("'", " ").split()
    out = []
    for token in tokens:
        if token in SHELL_SEPARATORS:
            break
        out.append(token)
    return out


def _commands_in_text(doc: Path, line: int, text: str) -> list[Command]:
    found = []
    matches = list(TOOL.finditer(text))
    for i, m in enumerate(matches):
        end = matches[i + 1].start() if i + 1 < len(matches) else len(text)
        args = _tokens(text[m.end():end])
        tool = m.group("tool").removeprefix("./")
        found.append(Command(doc, line + text.count("\n", 0, m.start()), tool, tuple(args)))
    return found


def _logical_lines(lines: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """Join backslash continuations; drop shell comments."""
    out: list[tuple[int, str]] = []
    start, parts = None, []
    for number, line in lines:
        line = re.split(r"(?:^|\s)#", line, maxsplit=1)[0].rstrip()
        if start is None:
            start = number
        if line.endswith("\\"):
            parts.append(line[:-1])
            continue
        parts.append(line)
        out.append((start, " ".join(parts)))
        start, parts = None, []
    if parts:
        out.append((start, " ".join(parts)))
    return out


def _paragraphs(lines: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """Prose lines grouped into paragraphs (inline code spans may wrap across lines)."""
    out, start, parts, last = [], None, [], None
    for number, line in lines:
        if not line.strip() or (last is not None and number != last + 1):
            if parts:
                out.append((start, "\n".join(parts)))
            start, parts = None, []
        if line.strip():
            if start is None:
                start = number
            parts.append(line)
        last = number
    if parts:
        out.append((start, "\n".join(parts)))
    return out


def _spans(prose: list[tuple[int, str]]) -> list[tuple[int, str]]:
    spans = []
    for number, para in _paragraphs(prose):
        for span in INLINE.finditer(para):
            spans.append((number + para.count("\n", 0, span.start()), span.group(2)))
    return spans


def code_pieces(text: str) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """Fenced code lines, and inline code spans with the line each starts on."""
    code, prose = split_fences(text)
    return code, _spans(prose)


def find_commands(doc: Path, text: str | None = None) -> list[Command]:
    """Every project-CLI command line of a Markdown file, with the line it starts on."""
    text = doc.read_text(encoding="utf-8") if text is None else text
    code, spans = code_pieces(text)
    found = []
    for number, line in _logical_lines(code):
        found += _commands_in_text(doc, number, line)
    for number, span in spans:
        found += _commands_in_text(doc, number, span.replace("\\\n", " ").replace("\n", " "))
    return sorted(found, key=lambda c: c.line)


def cli_commands(doc: str, tool: str) -> list[Command]:
    """The commands of ``tool`` (``tools/x.py``) in ``doc`` (relative to the repository)."""
    return [c for c in find_commands(REPO / doc) if c.tool == tool]


def option_values(cmd: Command, option: str) -> list[str]:
    """The arguments after ``option`` up to the next option (``[]`` when it is absent)."""
    args = list(cmd.args)
    if option not in args:
        return []
    rest = args[args.index(option) + 1:]
    end = next((i for i, a in enumerate(rest) if a.startswith("--")), len(rest))
    return rest[:end]


def _is_program(word: str) -> bool:
    """A word a shell runs: an interpreter, a project CLI, or a program on PATH or beside this
    interpreter (.venv/bin: wandb, pip)."""
    return bool(PYTHON.match(word) or TOOL.fullmatch(word) or shutil.which(word)
                or (Path(sys.executable).parent / word).is_file())


def _is_command(span: str) -> bool:
    """An inline span that is a command: two words or more, the first (after ``VAR=value``
    assignments) a program, or ``--options`` to add to the command before it."""
    try:
        words = shlex.split(span)
    except ValueError:  # an unbalanced quote: no command
        return False
    while words and ASSIGNMENT.match(words[0]):
        words = words[1:]
    return len(words) >= 2 and (words[0].startswith("--") or _is_program(words[0]))


def shell_commands(doc: Path, text: str | None = None) -> list[tuple[int, str]]:
    """Every shell command of a Markdown file, in order, each once: (line it first appears
    on, its text with whitespace collapsed). Lines of ```bash/sh/shell blocks (continuations
    joined, comments dropped) and inline spans that :func:`_is_command`."""
    text = doc.read_text(encoding="utf-8") if text is None else text
    code, prose, fence = [], [], None
    for number, line in enumerate(text.splitlines(), 1):
        m = FENCE.match(line)
        if m:
            fence = None if fence is not None else line.strip()[3:].strip().lower()
            continue
        if fence is None:
            prose.append((number, line))
        elif fence in SHELL_FENCES:
            code.append((number, line))
    found = [(n, line) for n, line in _logical_lines(code) if line.strip()]
    found += [(n, span) for n, span in _spans(prose) if _is_command(span)]
    seen, out = set(), []
    for number, piece in sorted(found, key=lambda f: f[0]):  # stable: in reading order
        command = " ".join(piece.replace("\\\n", " ").split())
        if command not in seen:
            seen.add(command)
            out.append((number, command))
    return out
