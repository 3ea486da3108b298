"""The one atomic writer: write a temp file beside the target, fsync it, ``os.replace`` it,
then fsync the folder.

A reader, or a rerun after an interruption (a killed job, a lost node), sees either the old
file or the complete new one, never a half-written file. The file's fsync makes its bytes
durable before the rename; the folder's fsync makes the rename itself durable, so a crash
right after a write cannot bring back the old file (or no file). Temp files are named
``.<name>.tmp<pid><suffix>`` (the suffix kept for writers that pick a format by it, such
as OpenCV and matplotlib) and are removed when the write fails. A whole folder is replaced
by a staged one with ``replace_dir``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


def fsync_dir(folder: str | os.PathLike) -> None:
    """Make the entries of ``folder`` (a rename into it) durable; a no-op where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems (and Windows) cannot fsync a folder
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path to write; on success it replaces ``path``, on error it is removed.

    The caller writes the temp file by any means (``np.save``, ``cv2.imwrite``, a figure's
    ``savefig``); it is fsynced, renamed onto ``path`` and the folder is fsynced.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        _fsync_file(tmp)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as e:
        if e.filename is None:  # a write's error (a full disk) names no file: name the target
            e.filename = str(path)
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


def replace_dir(staged: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Replace folder ``target`` (if any) by the complete folder ``staged``; returns ``target``.

    Both must be on one file system (``staged`` is best a hidden sibling of ``target``).
    Every file and folder of ``staged`` is fsynced first; then the old ``target`` is renamed
    aside, ``staged`` renamed in, the parent fsynced and only then the old one removed, so a
    reader finds no ``target`` only between two renames. A crash in that window leaves the old
    folder whole at ``.<name>.old<pid>`` beside it; a failed second rename puts it back.
    """
    staged, target = Path(staged), Path(target)
    for f in staged.rglob("*"):
        if f.is_file() and not f.is_symlink():
            _fsync_file(f)
        elif f.is_dir():
            fsync_dir(f)
    fsync_dir(staged)
    old = target.with_name(f".{target.name}.old{os.getpid()}")
    shutil.rmtree(old, ignore_errors=True)
    had_old = os.path.lexists(target)
    if had_old:
        os.replace(target, old)
    try:
        os.replace(staged, target)
    except BaseException:
        if had_old:
            os.replace(old, target)
        raise
    fsync_dir(target.parent)
    if had_old:
        shutil.rmtree(old, ignore_errors=True)
    return target


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Atomically write ``data`` to ``path``; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write ``text`` (UTF-8) to ``path``; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | os.PathLike, obj, indent: int | None = None,
               sort_keys: bool = False) -> Path:
    """Atomically write ``obj`` as JSON (a trailing newline when indented); returns ``path``."""
    text = json.dumps(obj, indent=indent, sort_keys=sort_keys)
    return write_text(path, text + "\n" if indent is not None else text)
