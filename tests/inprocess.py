"""How the tests run the repository's scripts, and the repository root they run them in.

A tool runs in the test's own process (:func:`run_tool`), as its script runs it
(``run_guarded(main)``): the same exit status, stdout and stderr, without paying the tool's
imports (torch, detectron2: a few seconds) at every call. A test that needs a real process
(a fresh interpreter's exit status or imports, SIGKILL or Ctrl-C, SLURM, a training, a
Blender render, several runs at once) starts one with :func:`run_python` or
:func:`start_python`, the one place that runs ``sys.executable``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import subprocess
import sys
import time
from pathlib import Path

from riskmap.utils.cli import run_guarded

REPO = Path(__file__).resolve().parent.parent
_TOOLS: dict[Path, object] = {}


def load_tool(path: str | os.PathLike):
    """The module of a script (``tools/x.py``, ``train_net.py``: relative to the repository
    or absolute), loaded once; its ``__main__`` block does not run."""
    path = REPO / path
    if path not in _TOOLS:
        spec = importlib.util.spec_from_file_location(f"tool_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        _TOOLS[path] = module
    return _TOOLS[path]


def _checked(r: subprocess.CompletedProcess, what, check: bool) -> subprocess.CompletedProcess:
    if check and r.returncode != 0:
        raise AssertionError(f"{what} exited {r.returncode}:\n{r.stderr[-4000:]}")
    return r


def run_tool(path: str | os.PathLike, *args, cwd: str | os.PathLike = REPO,
             env: dict | None = None, check: bool = False) -> subprocess.CompletedProcess:
    """``python <path> <args>`` in this process: a CompletedProcess with its exit status
    (argparse's exit included), stdout and stderr; ``env``: the environment to run it in
    (restored after); ``check``: raise AssertionError (with stderr's tail) unless it exits 0.
    What the tool logs goes to pytest's log capture, not to stderr: a test that reads the log
    runs the tool with :func:`run_python`."""
    main = load_tool(path).main
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    old, old_env = Path.cwd(), dict(os.environ)
    os.chdir(cwd)
    if env is not None:
        os.environ.clear()
        os.environ.update(env)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = run_guarded(main, argv)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    finally:
        os.chdir(old)
        if env is not None:
            os.environ.clear()
            os.environ.update(old_env)
    return _checked(subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue()),
                    path, check)


def python_argv(*args) -> list[str]:
    """The command line ``python <args>`` with this interpreter; a first argument that is no
    option (``-c``, ``-m``) is a script of the repository (``tools/x.py``, ``train_net.py``),
    found wherever the process runs."""
    first, *rest = (str(a) for a in args)
    if not first.startswith("-"):
        first = str(REPO / first)
    return [sys.executable, first, *rest]


def run_python(*args, cwd: str | os.PathLike = REPO, env: dict | None = None,
               timeout: float = 600, check: bool = False) -> subprocess.CompletedProcess:
    """``python <args>`` (see :func:`python_argv`) as a new process that has ``timeout`` s:
    its exit status and text stdout and stderr; ``env``: its whole environment (default:
    this one's); ``check``: raise AssertionError (with stderr's tail) unless it exits 0."""
    argv = python_argv(*args)
    r = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    return _checked(r, " ".join(argv[1:3]), check)


def start_python(*args, cwd: str | os.PathLike = REPO, env: dict | None = None,
                 **popen) -> subprocess.Popen:
    """``python <args>`` (see :func:`python_argv`) started and left running: its Popen
    (``popen``: Popen's other options: pipes, ``start_new_session``); the caller waits."""
    return subprocess.Popen(python_argv(*args), cwd=cwd, env=env, **popen)


def wait_for(predicate, timeout_s: float, what: str, poll_s: float = 0.1):
    """``predicate()``'s first true value, asked every ``poll_s`` s; AssertionError naming
    ``what`` after ``timeout_s`` s."""
    deadline = time.monotonic() + timeout_s
    while not (value := predicate()):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)
    return value


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


def kill_to_zombie(proc: subprocess.Popen) -> None:
    """Kill ``proc`` and wait until it is a zombie: exited, not reaped until ``proc.wait()``."""
    proc.kill()
    deadline = time.monotonic() + 30
    while _state(proc.pid) != "Z" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _state(proc.pid) == "Z"
