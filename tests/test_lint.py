"""The code passes ruff with the project's settings (pyproject.toml)."""

from inprocess import REPO, run_python


def test_ruff_clean():
    r = run_python("-m", "ruff", "check", ".", cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
