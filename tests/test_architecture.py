"""The dependency rule and the purity of the firmware core, checked on the source itself."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = {"protocol", "agent", "world", "deploy"}
ALLOWED = {
    "protocol": set(),
    "agent": {"protocol"},
    "world": {"protocol"},
    "deploy": {"protocol", "agent", "world"},
}
FIRMWARE_CORE = ["firmware", "factor_graph", "exchange", "behaviours", "knowledge", "gaussian", "params"]
"""Everything Firmware.step reaches: no simulator, transport, viewer, clock or global RNG."""
FORBIDDEN_IN_CORE = {"zenoh", "pymunk", "rerun", "time", "datetime", "random", "os", "socket", "asyncio",
                     "threading", "msgpack"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_dependency_rule(package):
    for path in (ROOT / package).rglob("*.py"):
        ours = _imports(path) & OURS - {package}
        assert ours <= ALLOWED[package], f"{path.relative_to(ROOT)} imports {sorted(ours - ALLOWED[package])}"


def test_only_session_module_imports_zenoh_in_protocol():
    for path in (ROOT / "protocol").glob("*.py"):
        if path.name != "session.py":
            assert "zenoh" not in _imports(path), path.name


@pytest.mark.parametrize("module", FIRMWARE_CORE)
def test_firmware_core_is_pure(module):
    bad = _imports(ROOT / "agent" / f"{module}.py") & FORBIDDEN_IN_CORE
    assert not bad, f"agent/{module}.py imports {sorted(bad)}"
    src = (ROOT / "agent" / f"{module}.py").read_text()
    assert "np.random.seed" not in src and "np.random.random(" not in src
