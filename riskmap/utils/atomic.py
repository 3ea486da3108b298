"""The one atomic writer: write a temp file beside the target, fsync it, ``os.replace`` it,
then fsync the folder.

A reader, or a rerun after an interruption (a killed job, a lost node), sees either the old
file or the complete new one, never a half-written file. The file's fsync makes its bytes
durable before the rename; the folder's fsync makes the rename itself durable, so a crash
right after a write cannot bring back the old file (or no file). Temp files are named
``.<name>.tmp<pid><suffix>`` (the suffix kept for writers that pick a format by it, such
as OpenCV and matplotlib) and are removed when the write fails. A whole folder is replaced
by a staged one with ``replace_dir``.

What a killed run (SIGKILL: no cleanup runs) left is removed by the next write of the same
name: :func:`remove_stale` drops every ``.<name>.tmp<pid>*`` and ``.<name>.old<pid>`` of a
pid that no longer lives (an ``.old`` folder is put back first when ``<name>`` is missing),
so a rerun equals a clean run. Inside :func:`commit_together` the writes of one command are
staged and renamed into place together at its end: an interruption before then leaves every
old output (or none), never a mix of old and new. :func:`safe_name` checks a user's string
that becomes a file name (``--name``), so no output escapes its folder.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

from riskmap.utils.process import pid_alive

# (temp, target, staging root to remove after the rename or None, is a folder) of the open
# commit_together, in the order written; None outside one.
_pending: list[tuple[Path, Path, Path | None, bool]] | None = None
# folder -> (its (mtime, size) when this process last listed it or renamed into it, what a
# killed run may have left there by name): unchanged by others since, it is not listed again.
_scanned: dict[str, tuple[tuple[int, int] | None, dict]] = {}


def _state(folder: str) -> tuple[int, int] | None:
    try:
        st = os.stat(folder)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def fsync_dir(folder: str | os.PathLike) -> None:
    """Make the entries of ``folder`` (a rename into it) durable; a no-op where unsupported."""
    key = os.fspath(folder)
    if key in _scanned:  # this process's own rename: the listing still holds
        _scanned[key] = (_state(key), _scanned[key][1])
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


def _rename(src: Path, dst: Path) -> None:
    """``os.replace``: the one rename that puts an output into place."""
    os.replace(src, dst)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


_LEFT = re.compile(r"\.(.+)\.(tmp|old)(\d+)")  # .<name>.tmp<pid>..., .<name>.old<pid>


def _left_behind(folder: str) -> dict[str, list[tuple[str, str, int]]]:
    """name -> [(entry, "tmp" or "old", pid)] of the temp files and folders in ``folder``."""
    found: dict[str, list[tuple[str, str, int]]] = {}
    try:
        entries = [e.name for e in os.scandir(folder)]
    except OSError:
        return found
    for entry in entries:
        m = _LEFT.match(entry)
        if m is None or (m.group(2) == "old" and m.end() != len(entry)):
            continue
        found.setdefault(m.group(1), []).append((entry, m.group(2), int(m.group(3))))
    return found


def remove_stale(path: str | os.PathLike) -> None:
    """Remove what a killed run left beside ``path``: ``.<name>.tmp<pid>*`` (files or staged
    folders) and ``.<name>.old<pid>`` of pids that no longer live; an ``.old`` folder (the
    old ``path`` renamed aside by :func:`replace_dir`) is renamed back first when ``path``
    is missing. This process's own and a live process's are left alone. A folder is listed
    once and again only when another process changed it, so n writes into one folder cost
    one listing, not n."""
    path = Path(path)
    folder = os.fspath(path.parent)
    state = _state(folder)
    if state is None:
        return
    cached = _scanned.get(folder)
    if cached is None or cached[0] != state:
        cached = _scanned[folder] = (state, _left_behind(folder))
    changed = False
    for entry, kind, pid in cached[1].pop(path.name, []):
        if pid == os.getpid() or pid_alive(pid):
            continue
        p = Path(folder, entry)
        if kind == "old" and not os.path.lexists(path):
            os.replace(p, path)  # the kill came between replace_dir's two renames
        else:
            _remove(p)
        changed = True
    if changed:
        _scanned[folder] = (_state(folder), cached[1])


@contextlib.contextmanager
def commit_together() -> Iterator[None]:
    """Stage every atomic write inside (:func:`atomic_path`, :func:`replace_dir`) and rename
    them all into place when the block ends without an error; an error or a Ctrl-C inside
    removes them all, so the outputs stay as they were. A write of the same path twice keeps
    the last. Nests: only the outermost block commits. Read no output back inside the block
    (it is still the old one)."""
    global _pending
    if _pending is not None:
        yield
        return
    _pending = pending = []
    try:
        yield
        for _, target, _, is_dir in pending:  # before the first rename: all or none
            if not is_dir and target.is_dir() and not target.is_symlink():
                raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target))
        folders = set()
        while pending:
            tmp, target, root, is_dir = pending[0]
            if is_dir:
                _swap_dir(tmp, target)
                if root is not None:
                    shutil.rmtree(root, ignore_errors=True)
            else:
                _rename(tmp, target)
            pending.pop(0)
            folders.add(target.parent)
        for folder in folders:
            fsync_dir(folder)
    except BaseException:
        for tmp, _, root, _ in pending:  # those not renamed yet
            _remove(root if root is not None else tmp)
        raise
    finally:
        _pending = None


def _stage(tmp: Path, target: Path, root: Path | None, is_dir: bool) -> None:
    """Add a written temp (file or folder) to the open :func:`commit_together`."""
    _pending[:] = [p for p in _pending if p[1] != target] + [(tmp, target, root, is_dir)]


def beside(path: str | os.PathLike, *suffixes: str, option: str = "--out") -> list[Path]:
    """``path`` with each of ``suffixes``: the files a command writes beside its main output;
    ValueError naming ``option`` when one of them is ``path`` itself (``--out table.md``
    beside a table's ``.md``): the writes would replace each other."""
    path = Path(path)
    out = [path.with_suffix(s) for s in suffixes]
    if path in out:
        raise ValueError(f"{option} {path}: its {path.suffix} file is also written beside it "
                         f"({', '.join(suffixes)}); give the main file another suffix, e.g. "
                         f"{path.with_suffix('.tex').name}")
    return out


def check_not_input(out: str | os.PathLike, option: str, files=(), folders=()) -> None:
    """ValueError naming ``option`` when the output ``out`` is one of the input ``files`` or
    an existing file inside one of the input ``folders`` (None entries are skipped): the
    command would replace what it reads."""
    target = Path(out).resolve()
    hit = [f for f in files if f and Path(f).resolve() == target]
    if not hit and target.is_file():
        hit = [d for d in folders if d and target.is_relative_to(Path(d).resolve())]
    if hit:
        raise ValueError(f"{option} {out} would replace an input of this command ({hit[0]}); "
                         "write the output elsewhere")


# The longest name a user may give an output (UTF-8 bytes): file systems take 255 a name,
# and the outputs add their suffixes (``_semantic_occupancy.npy``) and temp names
# (``.<name>.tmp<pid>``) to it.
MAX_NAME_BYTES = 180


def safe_name(value: str, option: str, folder_option: str = "--out") -> str:
    """``value`` if it is a plain file name (no folder part, not ``.``/``..``, not empty, no
    NUL), else ValueError naming ``option`` and the fix (``folder_option`` chooses the
    folder): outputs named after it stay in their folder."""
    bad = (not value or value in (".", "..") or "\0" in value or "/" in value
           or (os.sep != "/" and os.sep in value) or (os.altsep and os.altsep in value)
           or Path(value).is_absolute() or Path(value).name != value)
    if len(os.fsencode(value)) > MAX_NAME_BYTES:
        raise ValueError(f"{option} {value[:40]!r}...: {len(os.fsencode(value))} bytes is too "
                         f"long a file name (at most {MAX_NAME_BYTES}: the suffixes and temp "
                         "names added to it must fit a file system's 255); choose a shorter one")
    if bad:
        raise ValueError(f"{option} {value!r} is not a plain file name: give a name without "
                         "folders, '/' or '..' (the outputs go into the output folder); "
                         f"choose the folder with {folder_option}")
    return value


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path to write; on success it replaces ``path``, on error it is removed.

    The caller writes the temp file by any means (``np.save``, ``cv2.imwrite``, a figure's
    ``savefig``); it is fsynced, renamed onto ``path`` and the folder is fsynced (inside
    :func:`commit_together`: at the end of that block). A killed run's temp files of
    ``path`` are removed first (:func:`remove_stale`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    done = False
    try:
        yield tmp
        _fsync_file(tmp)
        if _pending is not None:
            _stage(tmp, path, None, False)
        else:
            _rename(tmp, path)
            fsync_dir(path.parent)
        done = True
    except OSError as e:
        if e.filename is None:  # a write's error (a full disk) names no file: name the target
            e.filename = str(path)
        raise
    finally:
        if not (done and _pending is not None) and tmp.exists():
            tmp.unlink()


def replace_dir(staged: str | os.PathLike, target: str | os.PathLike,
                root: str | os.PathLike | None = None) -> Path:
    """Replace folder ``target`` (if any) by the complete folder ``staged``; returns ``target``.

    Both must be on one file system (``staged`` is best a hidden sibling of ``target``).
    Every file and folder of ``staged`` is fsynced first; then the old ``target`` is renamed
    aside, ``staged`` renamed in, the parent fsynced and only then the old one removed, so a
    reader finds no ``target`` only between two renames. A crash in that window leaves the old
    folder whole at ``.<name>.old<pid>`` beside it (the next write of ``target`` puts it back:
    :func:`remove_stale`, called here first too); a failed second rename puts it back.
    ``root``: a staging folder holding ``staged``, removed after the rename. Inside
    :func:`commit_together` the swap waits for the end of that block.
    """
    staged, target = Path(staged), Path(target)
    root = Path(root) if root is not None else None
    remove_stale(target)
    for f in staged.rglob("*"):
        if f.is_file() and not f.is_symlink():
            _fsync_file(f)
        elif f.is_dir():
            fsync_dir(f)
    fsync_dir(staged)
    if _pending is not None:
        _stage(staged, target, root, True)
        return target
    _swap_dir(staged, target)
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)
    return target


def _swap_dir(staged: Path, target: Path) -> None:
    old = target.with_name(f".{target.name}.old{os.getpid()}")
    shutil.rmtree(old, ignore_errors=True)
    had_old = os.path.lexists(target)
    if had_old:
        os.replace(target, old)
    try:
        _rename(staged, target)
    except BaseException:
        if had_old:
            os.replace(old, target)
        raise
    fsync_dir(target.parent)
    if had_old:
        shutil.rmtree(old, ignore_errors=True)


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
