"""The packages depend one way (ARCHITECTURE.md): every import of the project is read from the source.

engine imports nothing of the project; evolution only engine; worker only engine and evolution; server
only evolution and engine's pure parts (scene description, materials, VXA read/write); voxevo (the
commands, benchmarks and reports) imports everything and nothing imports it. Imports inside
functions and under `if TYPE_CHECKING:` count, and so do module names given as strings (to
`importlib.import_module`, in a lazy-import table, or after `-m` in a command line).
"""

from __future__ import annotations

import ast
import itertools
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("engine", "evolution", "server", "worker", "voxevo")
ALLOWED = {
    "engine": set(),
    "evolution": {"engine"},
    "worker": {"engine", "evolution"},
    "server": {"evolution", "engine"},  # engine: only ENGINE_PURE
    "voxevo": set(PACKAGES),
}
# The engine modules the server may import: no simulation, kernels or Numba among them.
ENGINE_PURE = ("engine", "engine.errors", "engine.materials", "engine.scene", "engine.vxa")
ENGINE_PURE_TREES = ("engine.vxa.",)  # the VXA reader and writer's own modules
IMPORT_CALLS = ("import_module", "__import__", "find_spec")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    """Whether `name` is a module or package of this tree."""
    base = ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _project(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _string_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """Module names given as strings: arguments of import calls, a dotted project module named in a
    literal (a lazy-import table), and the module after "-m" in a command line."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in IMPORT_CALLS:
                found += [(node.lineno, a.value) for a in node.args[:1]
                          if isinstance(a, ast.Constant) and isinstance(a.value, str)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value
            if "." in text and _project(text) and text.replace(".", "").replace("_", "").isalnum() \
                    and _is_module(text):
                found.append((node.lineno, text))
        if isinstance(node, ast.List | ast.Tuple):
            items = node.elts
            for a, b in itertools.pairwise(items):
                if isinstance(a, ast.Constant) and a.value == "-m" and isinstance(b, ast.Constant) \
                        and isinstance(b.value, str):
                    found.append((b.lineno, b.value))
    return found


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, module) for every import of a project module in the file, wherever it is."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, *([base] if base else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.append((node.lineno, sub if _is_module(sub) else base))
    found += _string_imports(tree)
    return [(line, name) for line, name in found if _project(name)]


def wrong_arrows(package: str) -> list[str]:
    """Each import in `package` that runs against the layering, as "file:line: a -> b"."""
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, name in sorted(set(imports_of(path))):
            target = name.split(".")[0]
            if target == package:
                continue
            where = f"{path.relative_to(ROOT)}:{line}: {package} -> {name}"
            if target not in ALLOWED[package]:
                bad.append(where)
            elif package == "server" and target == "engine" and not (
                    name in ENGINE_PURE or name.startswith(ENGINE_PURE_TREES)):
                bad.append(where + " (not one of engine's pure parts)")
    return bad


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_run_one_way(package):
    assert wrong_arrows(package) == []


def test_the_reader_sees_every_kind_of_import(tmp_path, monkeypatch):
    """A stray arrow of each kind is caught: a function's import, a relative one, an importlib string,
    a lazy table's entry and a `-m` command line."""
    lib = tmp_path / "engine"
    lib.mkdir()
    (lib / "__init__.py").write_text("")
    (tmp_path / "voxevo").mkdir()
    for name in ("__init__", "cli", "tools"):
        (tmp_path / "voxevo" / f"{name}.py").write_text("")
    (lib / "stray.py").write_text(
        "import importlib, sys\n"
        "from . import stray\n"
        "def f():\n    from voxevo.cli import main\n"
        "def g():\n    return importlib.import_module('voxevo')\n"
        "LAZY = {'x': 'voxevo.tools'}\n"
        "CMD = [sys.executable, '-m', 'voxevo', 'worker']\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert sorted(imports_of(lib / "stray.py")) == [
        (2, "engine.stray"), (4, "voxevo.cli"), (6, "voxevo"), (7, "voxevo.tools"), (8, "voxevo")]
    assert len(wrong_arrows("engine")) == 4


def test_the_server_may_import_only_engines_pure_parts(tmp_path, monkeypatch):
    for package, files in (("server", ("__init__", "a")), ("engine", ("__init__", "simulation", "scene"))):
        (tmp_path / package).mkdir()
        for name in files:
            (tmp_path / package / f"{name}.py").write_text("")
    (tmp_path / "server" / "a.py").write_text(
        "from engine.scene import Scene\n"
        "def f():\n    from engine import simulation\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert wrong_arrows("server") == [
        "server/a.py:3: server -> engine.simulation (not one of engine's pure parts)"]


HEAVY = ("numba", "engine.simulation", "engine.batch", "engine.kernels", "engine.drivers")


def _loaded_after(code: str) -> set[str]:
    """Modules of HEAVY loaded after running `code` in a fresh interpreter."""
    probe = f"{code}\nimport sys\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def test_importing_the_server_app_imports_no_numba(tmp_path):
    code = ("from server.app import create_app\nfrom server.settings import ServerSettings\n"
            f"create_app(ServerSettings(db={str(tmp_path / 'x.sqlite')!r}))")
    assert _loaded_after(code) == set()


def test_the_command_line_builds_without_numba():
    assert _loaded_after("from voxevo.cli import build_parser\nbuild_parser()") == set()


def _graph(package: str) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (anywhere in the file)."""
    graph: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        here = _module_name(path)
        graph[here] = {name for _, name in imports_of(path) if name.split(".")[0] == package and name != here}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_commands_and_tools_import_no_circle():
    """voxevo's modules import one another one way too (bench, bench_ab and bench_features were a circle)."""
    graph = {m: {t for t in targets if t != "voxevo"} for m, targets in _graph("voxevo").items()}
    assert _cycles(graph) == []
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
