"""The package's shape: a wheel with every subpackage, one-way imports, no path edits."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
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
    subprocess.run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path)], cwd=src, check=True, capture_output=True,
                   timeout=300)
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
    cmd = [str(lint)] if lint.is_file() else [
        sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
        "sys.exit(lint_imports_command())"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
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
