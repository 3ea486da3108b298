"""riskmap.utils.atomic: a folder replaced by a staged one, or left whole when that fails."""

from __future__ import annotations

import os

import pytest

from riskmap.utils import atomic


def _staged(folder, text):
    (folder / "sub").mkdir(parents=True)
    (folder / "sub" / "a.txt").write_text(text)
    return folder


def test_replace_dir_swaps_in_the_staged_folder(tmp_path):
    target = tmp_path / "files"
    atomic.replace_dir(_staged(tmp_path / ".files.tmp", "one"), target)  # no old folder
    assert (target / "sub" / "a.txt").read_text() == "one"
    (target / "stale.txt").write_text("from the first write")
    assert atomic.replace_dir(_staged(tmp_path / ".files.tmp", "two"), target) == target
    assert sorted(p.name for p in target.iterdir()) == ["sub"]
    assert (target / "sub" / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["files"]  # nothing left aside


def test_replace_dir_puts_the_old_folder_back_when_the_swap_fails(tmp_path, monkeypatch):
    target = _staged(tmp_path / "files", "old")
    staged = _staged(tmp_path / ".files.tmp", "new")
    real = os.replace

    def fail_on_the_staged(src, dst):
        if src == staged:
            raise OSError("cross-device link")
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", fail_on_the_staged)
    with pytest.raises(OSError, match="cross-device"):
        atomic.replace_dir(staged, target)
    assert (target / "sub" / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".files.tmp", "files"]
