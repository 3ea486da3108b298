"""The package's shape: a wheel with every subpackage, one-way imports, no path edits."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from inprocess import REPO, run_python

PACKAGE = REPO / "riskmap"
# Heavy optional dependencies: the only imports allowed inside functions.
LAZY_OK = ("bpy", "bmesh", "mathutils", "wandb", "submitit")


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, mods: dict[str, Path]) -> list[tuple[ast.AST, str, bool]]:
    """(node, imported riskmap module, inside a function) for each riskmap import of a file."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
             for n in ast.walk(f)}
    out = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            # ``from pkg import mod`` imports the submodule; ``from mod import name`` the module
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                       for a in node.names]
        for t in targets:
            out.append((node, t, id(node) in inner))
    return out


def test_wheel_holds_every_subpackage(tmp_path):
    # Built from a copy: setuptools' build/ folder in a checkout may hold stale modules.
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "runs", "datasets", "weights", "*.egg-info", "__pycache__"))
    run_python("-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q", "-w",
               tmp_path, cwd=src, timeout=300, check=True)
    wheel, = tmp_path.glob("riskmap-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {p.relative_to(REPO).as_posix() for p in PACKAGE.rglob("*.py")}
    packages = {p.parent.relative_to(REPO).as_posix() for p in PACKAGE.rglob("__init__.py")}
    assert {"riskmap/data", "riskmap/engine", "riskmap/experiments", "riskmap/utils",
            "riskmap/render", "riskmap/costmap", "riskmap/modeling"} <= packages
    assert not expected - names, f"missing from the wheel: {sorted(expected - names)}"
    assert not any(n.startswith("tests/") for n in names), "test code shipped in the wheel"


def test_import_layers_hold():
    """import-linter's contracts of pyproject.toml (the two stacks; the costmap's folders;
    costmap and render need no model; the real-time costmap core draws nothing; data never
    draws)."""
    lint = Path(sys.executable).parent / "lint-imports"
    if lint.is_file():
        res = subprocess.run([str(lint)], cwd=REPO, capture_output=True, text=True, timeout=300)
    else:  # no console script: the same command through this interpreter
        res = run_python("-c", "import sys; from importlinter.cli import lint_imports_command; "
                         "sys.exit(lint_imports_command())", timeout=300)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "BROKEN" not in res.stdout and "6 kept, 0 broken" in res.stdout, res.stdout


def _bpy_modules(mods: dict[str, Path]) -> set[str]:
    """riskmap modules that import bpy at their top: themselves heavy optional imports."""
    out = set()
    for name, path in mods.items():
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.Import) and any(a.name == "bpy" for a in node.names):
                out.add(name)
    return out


def test_no_import_cycles_and_no_lazy_imports_but_optional_ones():
    mods = _modules()
    heavy = _bpy_modules(mods)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    lazy = []
    for name, path in mods.items():
        for node, target, inside in _imports(path, mods):
            root = target.split(".")[0]
            if inside and root not in LAZY_OK and target not in heavy:
                lazy.append(f"{path.relative_to(REPO)}:{node.lineno} imports {target}")
            if target in mods and target != name:
                graph[name].add(target)
    assert not lazy, "imports inside functions (only bpy, wandb, submitit may be lazy):\n" + \
        "\n".join(lazy)

    # Depth-first search for a cycle among the modules.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (cycle := visit(n)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            cycle = visit(m)
            assert cycle is None, "import cycle: " + " -> ".join(cycle)


def _path_edits(path: Path) -> list[int]:
    """Lines of a file that edit the import path: sys.path.insert/append/extend, or that set
    PYTHONPATH (``env["PYTHONPATH"] = ...``, ``{"PYTHONPATH": ...}``, ``PYTHONPATH=...``).

    Parsed, not grepped, so strings that merely name these (as here) do not count.
    """
    lines = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            f = node.func
            if (f.attr in ("insert", "append", "extend") and isinstance(f.value, ast.Attribute)
                    and f.value.attr == "path" and isinstance(f.value.value, ast.Name)
                    and f.value.value.id == "sys"):
                lines.append(node.lineno)
        if isinstance(node, ast.Call) and any(k.arg == "PYTHONPATH" for k in node.keywords):
            lines.append(node.lineno)
        if isinstance(node, ast.Dict) and any(
                isinstance(k, ast.Constant) and k.value == "PYTHONPATH" for k in node.keys):
            lines.append(node.lineno)
        if (isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store)
                and isinstance(node.slice, ast.Constant) and node.slice.value == "PYTHONPATH"):
            lines.append(node.lineno)
    return sorted(set(lines))


def test_no_script_edits_the_import_path():
    """Scripts and tests (and their subprocesses) import the editable install, not the tree."""
    files = [REPO / "train_net.py", *(REPO / "tools").glob("*.py"), *PACKAGE.rglob("*.py"),
             *(REPO / "tests").rglob("*.py")]
    edits = [f"{p.relative_to(REPO)}:{i}" for p in files for i in _path_edits(p)]
    assert not edits, f"scripts must import the installed package: {edits}"


def test_the_path_edit_check_can_fail(tmp_path):
    """The guard above finds each planted way of editing the import path."""
    planted = tmp_path / "planted.py"
    planted.write_text(
        'import os, sys\n'
        'sys.path.insert(0, "..")\n'
        'sys.path.append("..")\n'
        'env = dict(os.environ)\n'
        'env["PYTHONPATH"] = ".."\n'
        'os.environ["PYTHONPATH"] = ".."\n'
        'run(env={**os.environ, "PYTHONPATH": ".."})\n'
        'run(env=dict(os.environ, PYTHONPATH=".."))\n'
        'x = env["PYTHONPATH"]  # reading it is fine\n')
    assert _path_edits(planted) == [2, 3, 5, 6, 7, 8]


def test_the_cycle_check_can_fail(tmp_path, monkeypatch):
    """The cycle search finds a planted a -> b -> a cycle (guards the test above)."""
    pkg = tmp_path / "riskmap"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("from riskmap.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from riskmap.sub.a import x\n")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    try:
        test_no_import_cycles_and_no_lazy_imports_but_optional_ones()
    except AssertionError as e:
        assert "riskmap/sub/b.py:2 imports riskmap.sub.a" in str(e)
    else:
        raise AssertionError("the planted lazy import was not found")
    (pkg / "sub" / "b.py").write_text("from riskmap.sub.a import x\n")
    try:
        test_no_import_cycles_and_no_lazy_imports_but_optional_ones()
    except AssertionError as e:
        assert "import cycle: riskmap.sub.a -> riskmap.sub.b -> riskmap.sub.a" in str(e)
    else:
        raise AssertionError("the planted cycle was not found")


# ---------------------------------------------------------------------------- the tests' helpers

LOADERS = {"spec_from_file_location", "module_from_spec", "import_module", "__import__"}
PROCESS_CALLS = {"run", "Popen", "call", "check_call", "check_output"}


def _is_sys_executable(node: ast.AST) -> bool:
    return (isinstance(node, ast.Attribute) and node.attr == "executable"
            and isinstance(node.value, ast.Name) and node.value.id == "sys")


def _climbs_from_file(node: ast.AST) -> bool:
    """``<...__file__...>.parent.parent`` or ``.parents[i]``: a path up to the repository."""
    up = (isinstance(node, ast.Attribute) and node.attr == "parent"
          and isinstance(node.value, ast.Attribute) and node.value.attr == "parent") or (
        isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
        and node.value.attr == "parents")
    return up and any(isinstance(n, ast.Name) and n.id == "__file__" for n in ast.walk(node))


def _helper_bypasses(path: Path) -> list[str]:
    """Lines of a file of tests/ that do by hand what tests/inprocess.py does once (REPO,
    load_tool, run_tool, run_python, start_python): an import of a test module (shared code
    lives in helper modules, shared fixtures in conftest.py), a REPO or ROOT of its own or a
    path climbed from ``__file__`` to the repository, a script loaded with importlib, python
    started with ``sys.executable``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        if any(part.startswith("test_") for name in names for part in name.split(".")):
            found.append(f"{path.name}:{node.lineno} imports a test module")
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(n, ast.Name) and n.id in ("REPO", "ROOT")
               for t in targets for n in ast.walk(t)):
            found.append(f"{path.name}:{node.lineno} defines REPO/ROOT")
        if _climbs_from_file(node):
            found.append(f"{path.name}:{node.lineno} climbs from __file__ to the repository")
        called = node.func if isinstance(node, ast.Call) else None
        name = getattr(called, "attr", getattr(called, "id", None))
        if name in LOADERS:
            found.append(f"{path.name}:{node.lineno} loads a module by hand ({name})")
        starts_python = (
            isinstance(node, (ast.List, ast.Tuple)) and node.elts
            and _is_sys_executable(node.elts[0])) or (
            isinstance(called, ast.Attribute) and called.attr in PROCESS_CALLS
            and isinstance(called.value, ast.Name) and called.value.id == "subprocess"
            and any(_is_sys_executable(n) for a in node.args for n in ast.walk(a)))
        if starts_python:
            found.append(f"{path.name}:{node.lineno} starts sys.executable itself")
    return sorted(set(found), key=lambda s: (s.split(":")[0], int(s.split(":")[1].split()[0])))


def test_tests_use_the_one_runner_loader_and_repo():
    """Every file of tests/ but tests/inprocess.py itself: no imports between test modules, no
    REPO of its own, no hand-rolled tool loader, no python started but through the helper."""
    files = sorted(p for p in (REPO / "tests").glob("*.py") if p.name != "inprocess.py")
    found = [line for p in files for line in _helper_bypasses(p)]
    assert not found, "use tests/inprocess.py, conftest.py and the helper modules:\n" + \
        "\n".join(found)


def test_the_helper_check_can_fail(tmp_path):
    """The check above finds each planted bypass, and not what only looks like one."""
    planted = tmp_path / "test_planted.py"
    planted.write_text(
        "import subprocess, sys\n"
        "from test_training import FAST\n"
        "import tests.test_sweep\n"
        "REPO = Path(__file__).resolve().parent.parent\n"
        "root = Path(__file__).resolve().parents[1]\n"
        "spec = importlib.util.spec_from_file_location('t', 'tools/x.py')\n"
        "subprocess.run([sys.executable, 'tools/x.py'])\n"
        "CLI = (sys.executable, 'tools/y.py')\n"
        "subprocess.Popen(sys.executable)\n"
        "lint = Path(sys.executable).parent / 'lint-imports'  # a path, not a process\n"
        "DATA = Path(__file__).parent / 'data'  # beside the file, not the repository\n"
        "from pytest_timeout import x  # not a test module\n")
    assert [line.split(" ", 1)[0] for line in _helper_bypasses(planted)] == [
        f"test_planted.py:{i}" for i in (2, 3, 4, 4, 5, 6, 7, 8, 9)]
