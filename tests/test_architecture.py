"""The house rules, checked on the source itself (CONTRIBUTING.md, "Layout" and "The rules").

1. One import namespace: the folders install as `dsa` (deploy/), `dsa.agent`, `dsa.world` and
   `dsa.protocol`; no file imports the folders by their bare names.
2. The dependency rule: protocol/ imports none of ours; agent/ and world/ import only
   protocol/; deploy/ composes them.
3. Pure cores: nothing under agent/, world/ or protocol/ imports a transport, a viewer, a
   command line, a thread or a clock, or reads the environment: those belong to the process
   shells in deploy/shells/. The firmware (agent/) does not touch the simulator either.
4. Only deploy/shells/session.py imports zenoh.
5. No import cycles.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"deploy": "dsa", "agent": "dsa.agent", "world": "dsa.world", "protocol": "dsa.protocol"}
"""Folder -> the package it installs as (pyproject.toml, [tool.setuptools.package-dir])."""
ALLOWED = {
    "protocol": set(),
    "agent": {"protocol"},
    "world": {"protocol"},
    "deploy": {"protocol", "agent", "world"},
}
PURE = ("agent", "world", "protocol")
FORBIDDEN_IN_PURE = {"zenoh", "rclpy", "rerun", "argparse", "asyncio", "threading", "time", "signal",
                     "subprocess", "socket", "multiprocessing", "concurrent", "queue", "selectors", "tqdm"}
"""What a pure core never imports: transports, the viewer, the command line, threads, clocks."""
FORBIDDEN_IN_FIRMWARE = {"pymunk", "random", "datetime", "msgpack", "matplotlib"}
"""And the firmware (agent/) also never touches the simulator, the global RNG or the wall calendar."""
BARE = {"agent", "world", "protocol", "deploy"}


def _sources(folder: str) -> list[Path]:
    return sorted(p for p in (ROOT / folder).rglob("*.py") if "ros2" not in p.relative_to(ROOT).parts)


def _module_name(path: Path) -> str:
    """The installed dotted name of a file under one of FOLDERS."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([FOLDERS[parts[0]], *parts[1:]])


def _absolute_imports(path: Path) -> list[tuple[str, list[str]]]:
    """Every import of `path` as (module, names), relative imports resolved, lazy ones included."""
    tree = ast.parse(path.read_text(), str(path))
    me = _module_name(path) if path.relative_to(ROOT).parts[0] in FOLDERS else ""
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: list[tuple[str, list[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((a.name, []) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.append((base, [a.name for a in node.names]))
    return out


def _folder_of(module: str) -> str | None:
    """Which of our folders an imported dotted name belongs to (None: not ours)."""
    for folder, pkg in sorted(FOLDERS.items(), key=lambda kv: -len(kv[1])):
        if module == pkg or module.startswith(pkg + "."):
            return folder
    return None


def _top_names(path: Path) -> set[str]:
    return {m.split(".")[0] for m, _ in _absolute_imports(path)}


def test_one_namespace_no_bare_imports():
    files = [p for d in (*FOLDERS, "tests", "bench", "tools") for p in (ROOT / d).rglob("*.py")]
    bad = [f"{p.relative_to(ROOT)}: import {m}" for p in files for m, _ in _absolute_imports(p)
           if m.split(".")[0] in BARE]
    assert not bad, "import the installed names (dsa, dsa.agent, ...), not the folders:\n" + "\n".join(bad)


@pytest.mark.parametrize("folder", sorted(ALLOWED))
def test_dependency_rule(folder):
    for path in _sources(folder):
        ours = {f for m, _ in _absolute_imports(path) if (f := _folder_of(m))} - {folder}
        assert ours <= ALLOWED[folder], f"{path.relative_to(ROOT)} imports {sorted(ours - ALLOWED[folder])}"


@pytest.mark.parametrize("folder", sorted(FOLDERS))
def test_the_product_never_imports_the_tests(folder):
    """The object graph of tests/reference/ is the reference the array kernels are checked
    against, not code the product runs: one copy of the GBP arithmetic in the product."""
    bad = [f"{p.relative_to(ROOT)}: import {m}" for p in _sources(folder) for m, _ in _absolute_imports(p)
           if m.split(".")[0] == "tests"]
    assert not bad, "\n".join(bad)


def _reads_environ(path: Path) -> bool:
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv", "putenv") and \
                isinstance(node.value, ast.Name) and node.value.id == "os":
            return True
        if isinstance(node, ast.ImportFrom) and node.module == "os" and \
                any(a.name in ("environ", "getenv", "putenv") for a in node.names):
            return True
    return False


@pytest.mark.parametrize("folder", PURE)
def test_pure_cores(folder):
    """Whole folders, not a hand-kept list: a new module of a core is checked the day it lands."""
    forbidden = FORBIDDEN_IN_PURE | (FORBIDDEN_IN_FIRMWARE if folder == "agent" else set())
    for path in _sources(folder):
        bad = _top_names(path) & forbidden
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}: move that part to deploy/shells/"
        assert not _reads_environ(path), f"{path.relative_to(ROOT)} reads the environment: a shell's job"
        src = path.read_text()
        assert "np.random.seed" not in src and "np.random.random(" not in src, path


def test_the_rule_catches_a_violation(tmp_path, monkeypatch):
    """The checks above can fail: a module of agent/ that imports time is caught."""
    bad = tmp_path / "agent" / "clocky.py"
    bad.parent.mkdir()
    bad.write_text("import time\nfrom dsa.world import core\nimport os\nx = os.environ\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert _top_names(bad) & FORBIDDEN_IN_PURE == {"time"}
    assert _folder_of(_absolute_imports(bad)[1][0]) == "world"
    assert _reads_environ(bad)


def test_only_the_session_shell_imports_zenoh():
    users = sorted(str(p.relative_to(ROOT)) for f in FOLDERS for p in _sources(f) if "zenoh" in _top_names(p))
    assert users == ["deploy/shells/session.py"]


def test_no_import_cycles():
    """No module of ours imports, directly or through others, a module that imports it back.

    Package __init__ modules are left out of the graph: importing `dsa.cli.run` runs
    `deploy/cli/__init__.py` first without that being a dependency of one on the other.
    """
    paths = {_module_name(p): p for f in FOLDERS for p in _sources(f)}
    known = set(paths)

    def deps(path: Path) -> set[str]:
        out = set()
        for base, names in _absolute_imports(path):
            for name in [base, *(f"{base}.{n}" for n in names)]:
                while name and name not in known:
                    name = name.rpartition(".")[0]
                if name and name != _module_name(path) and paths[name].name != "__init__.py":
                    out.add(name)
        return out

    graph = {m: deps(p) for m, p in paths.items() if p.name != "__init__.py"}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                pytest.fail("import cycle: " + " -> ".join([*stack[stack.index(d):], d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_no_file_outside_tests_over_600_lines():
    long = sorted(f"{p.relative_to(ROOT)}: {n}" for d in (*FOLDERS, "bench", "tools") for p in (ROOT / d).rglob("*.py")
                  if (n := len(p.read_text().splitlines())) > 600)
    assert not long, "split these (one idea per module):\n" + "\n".join(long)
