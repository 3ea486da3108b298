"""The one guard of every entry point (``train_net.py`` and each ``tools/*.py``).

``run_guarded(main)`` calls a CLI's ``main`` and turns the faults any command can meet into one line
on stderr and an exit status, never a traceback:

- a full disk (ENOSPC) or quota (EDQUOT), a read-only file system: ``error: ...`` naming the
  file, exit 2;
- a file where a folder is needed, or a folder where a file is needed, a permission denied,
  a symbolic link loop, a name too long, a path that does not exist: ``error: ...`` naming
  the path and what to do, exit 2;
- Ctrl-C (KeyboardInterrupt): ``interrupted: ...``, exit 130 (saying to rerun the command to
  resume only for a command that resumes: ``run_guarded(main, resumable=True)``).

A CLI names its output folders with ``watch_output`` once its arguments are parsed; when the
command then fails (exit 2) or is interrupted (Ctrl-C, exit 130), the empty folders it created
there are removed again, so an early error or a Ctrl-C leaves the output folder as it was.
Files are never removed: every file the project writes is complete
(``riskmap.utils.atomic``), and a partial result (a checkpoint, a render, the COCO builder's
cache) is what the same command resumes from.
"""

from __future__ import annotations

import errno
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

from riskmap.classes import REPO_ROOT

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a command stopped by Ctrl-C
DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}
# Folder levels below a watched output whose new empty folders a failed command removes
# (annotations/, heads/, layout_0000/images/): deeper ones are not looked at.
WATCH_DEPTH = 2

_watched: list[tuple[Path, set[Path] | None]] = []


def _dirs(root: Path, depth: int) -> set[Path]:
    found: set[Path] = set()
    level = [root]
    for _ in range(depth):
        nxt = []
        for d in level:
            try:
                nxt += [Path(e.path) for e in os.scandir(d)
                        if e.is_dir(follow_symlinks=False)]
            except OSError:
                continue
        found.update(nxt)
        level = nxt
    return found


def watch_output(path: str | os.PathLike) -> None:
    """Remember ``path`` (an output folder, existing or not) and the folders in it now."""
    p = Path(path)
    _watched.append((p, _dirs(p, WATCH_DEPTH) if p.is_dir() else None))


def _remove_new_empty_dirs() -> None:
    """Remove the empty folders created under the watched outputs since ``watch_output``."""
    for root, before in _watched:
        if not root.is_dir() or root.is_symlink():
            continue
        new = sorted(_dirs(root, WATCH_DEPTH) - (before or set()),
                     key=lambda d: len(d.parts), reverse=True)
        if before is None:
            new.append(root)
        for d in new:
            try:
                d.rmdir()  # only an empty folder: never a file, never a folder with files
            except OSError:
                pass
    _watched.clear()


def _where(e: OSError) -> str:
    names = [n for n in (e.filename, e.filename2) if n]
    return " -> ".join(str(n) for n in names) or "(the output)"


def fault_message(e: OSError) -> str | None:
    """One line naming the path and the fix for the faults of every tool; None for others."""
    where = _where(e)
    if e.errno in DISK_FULL:
        what = "the disk quota is exceeded" if e.errno != errno.ENOSPC else "the disk is full"
        folder = Path(e.filename).parent if e.filename else Path(".")
        return (f"{what} writing {where}: free space there (df -h {folder}) or choose another "
                "output folder, then rerun the same command (finished files are complete and "
                "kept, the partial file was removed)")
    if e.errno in (errno.EACCES, errno.EPERM):
        return (f"permission denied: {where}; choose a path you may read and write, or fix "
                "its permissions (ls -ld, chmod)")
    what = _PATH_FAULTS.get(e.errno)
    return f"{where}{what}" if what else None


# errno -> what follows the path in its one line
_PATH_FAULTS = {
    errno.EROFS: " is on a read-only file system: choose an output folder you can write",
    errno.ENOTDIR: (": a part of this path is a file where a folder is needed; remove or "
                    "rename that file, or choose another folder"),
    errno.EEXIST: " exists and is not a folder; remove or rename it, or choose another folder",
    errno.EISDIR: (" is a folder where a file is needed; give the path of a file, or remove "
                   "the folder"),
    errno.ELOOP: (": a symbolic link in this path points back to itself (a loop); remove or "
                  "fix the link (ls -l), or choose another path"),
    errno.ENAMETOOLONG: (": a file name in this path is too long for the file system (at most "
                         "255 bytes a name); choose a shorter name"),
    errno.ENOENT: ": no such file or folder; check the path",
}


def _os_error_in(e: BaseException) -> OSError | None:
    """The first OSError in ``e`` and its causes (libraries wrap the write that failed)."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno is not None:
            return e
        e = e.__cause__ or e.__context__
    return None


def run_guarded(main: Callable[..., int | None], *args, resumable: bool = False,
                **kwargs) -> int:
    """``main(*args, **kwargs)``'s exit status, with the faults above as one line each.
    ``resumable``: the command resumes from what an interrupted run left (a training's
    checkpoints, renders, a build cache), so Ctrl-C says to rerun it; other commands say that
    nothing was left half-written."""
    _watched.clear()
    try:
        rc = main(*args, **kwargs) or 0
    except KeyboardInterrupt:
        then = ("rerun the same command to resume" if resumable else
                "nothing is left half-written; rerun the command to start it again")
        print(f"interrupted (Ctrl-C): every file written so far is complete; {then}",
              file=sys.stderr)
        _remove_new_empty_dirs()
        return EXIT_INTERRUPTED
    except Exception as e:
        os_error = _os_error_in(e)
        msg = fault_message(os_error) if os_error is not None else None
        if msg is None:
            raise
        print(f"error: {msg}", file=sys.stderr)
        rc = EXIT_ERROR
    if rc == EXIT_ERROR:
        _remove_new_empty_dirs()
    _watched.clear()
    return rc


def fail(message: str) -> int:
    """Print ``error: message`` (one line) and return the error exit status."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    return EXIT_ERROR


def number_problem(option: str, value, *, low: float | None = None,
                   high: float | None = None, above: float | None = None) -> str | None:
    """What is wrong with a number option's value (or each of its values: ``nargs``), or
    None: each must be finite, >= ``low``, > ``above`` and <= ``high``. None (an option not
    given) is fine. The message names the option and its range, for ``p.error`` or
    :func:`fail`."""
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if v is None:
            continue
        shown = " ".join(f"{x:g}" for x in values if x is not None)
        want = [f">= {low:g}" if low is not None else "",
                f"> {above:g}" if above is not None else "",
                f"<= {high:g}" if high is not None else ""]
        want = " and ".join(w for w in want if w)
        if not math.isfinite(v):
            return f"{option} {shown}: must be a finite number" + (f" {want}" if want else "")
        if ((low is not None and v < low) or (above is not None and v <= above)
                or (high is not None and v > high)):
            return f"{option} {shown}: must be {want}"
    return None


def first_number_problem(checks) -> str | None:
    """The first :func:`number_problem` of ``checks``, (option, value, limits) triples with
    ``limits`` its keyword arguments, or None."""
    return next((bad for option, value, limits in checks
                 if (bad := number_problem(option, value, **limits))), None)


def check_folder(path: str | os.PathLike, *subfolders: str) -> Path:
    """Raise the OSError of a later ``mkdir`` now: ``path`` (and ``path/<sub>``) must be a
    folder or not exist yet, and so must every parent. Returns ``path``.

    Called before an expensive phase, so that an output path that is a file fails in a
    second instead of after the work (the guard above prints the error).
    """
    root = Path(path)
    for p in [*reversed(root.parents), root, *(root / s for s in subfolders)]:
        try:
            p.stat()
        except FileNotFoundError:
            continue
        except OSError as e:  # a symbolic link loop (ELOOP), a name too long
            raise OSError(e.errno, os.strerror(e.errno), str(p)) from None
        if not p.is_dir():
            code = errno.EEXIST if p in (root, *(root / s for s in subfolders)) else errno.ENOTDIR
            raise OSError(code, os.strerror(code), str(p))
    return root


def check_output_files(*paths: str | os.PathLike) -> None:
    """Raise the OSError of a later write now: each of ``paths`` must be a file or not exist
    yet, and its folder (and every parent) a folder or not exist yet. Called before an
    expensive phase, as :func:`check_folder`."""
    for p in map(Path, paths):
        if p.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(p))
        check_folder(p.parent)


def repo_path(path: str | os.PathLike) -> str:
    """``path`` where it exists; a relative one that does not, relative to the repository
    (the default ``configs/...`` of a tool, run from another folder); else as given, for its
    reader to name."""
    p = Path(path)
    if p.exists() or p.is_absolute() or not (REPO_ROOT / p).exists():
        return str(path)
    return str(REPO_ROOT / p)
