"""Compile the firmware core with mypyc in place, to measure it, and remove it again.

Why: the firmware is most of an in-process tick and it is pure-Python bytecode with no hot
spot left (docs/benchmarks.md, "What limits the speed"). mypyc compiles the same annotated
source to C extensions, the way black and mypy ship their own wheels; the .py files stay the
reference and keep running interpreted on a DOTS robot. Python imports `agent/x.cpython-*.so`
in preference to `agent/x.py`, so a build here changes what this tree runs, and nothing else.

    python tools/native.py build     # compile FIRMWARE_CORE in place (C sources under build/native/)
    python tools/native.py status    # which modules are compiled, and whether a source changed since
    python tools/native.py clean     # remove the compiled modules and build/native/

This is a measuring tool, not a supported build (docs/decisions.md, "The firmware core
is not compiled with mypyc": it gave 10 % fewer instructions per tick, every result bit-identical).
Clean up after measuring: a compiled module whose source changed since the build runs the
old code, which is why every build records its sources' SHA-256 (agent/_native.json,
gitignored with the .so files) and `status` names a stale module. Needs a C compiler,
Python's headers and mypyc (the `lint` extra) with setuptools 77 or newer.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
BUILD = ROOT / "build" / "native"

from dsa.cli import compiled_firmware_modules
from tools.typecheck import link_tree

FIRMWARE_CORE: tuple[str, ...] = (
    "dsa.agent.firmware",
    "dsa.agent.gaussian",
    "dsa.agent.exchange",
    "dsa.agent.behaviours",
    "dsa.agent.draws",
    "dsa.agent.knowledge",
    "dsa.agent.adversaries",
)
"""The Python modules `Firmware.step` reaches (the kernel modules, graph_kernels,
exchange_kernels and robust, are numba's to compile), and the adversaries (an interpreted class cannot
inherit from a compiled Firmware). protocol/ stays interpreted (its frames are msgspec
Structs, which mypyc cannot compile as native classes), and so does agent/firmware_params.py:
FirmwareParams is read once per robot, not per tick, and its class attributes are the CLI's
defaults, where a compiled class holds descriptors."""

GROUP = "dsa.agent._native"
"""mypyc's shared library for the group: agent/_native__mypyc.cpython-*.so."""

MANIFEST = "agent/_native.json"
"""Written by each build: module -> SHA-256 of the source it was compiled from."""


def _fail(msg: str) -> int:
    print(f"native: {msg}", file=sys.stderr)
    return 2


def _missing() -> str | None:
    """What the build needs and this machine lacks, as one line, or None."""
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc!r} not on PATH): install gcc (apt-get install gcc)"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        return "no Python.h for this interpreter: install its headers (apt-get install python3-dev)"
    try:
        import mypyc.build  # noqa: F401
        import setuptools
    except ImportError as e:
        return f"{e.name} is not installed: pip install -e '.[lint]'"
    if int(setuptools.__version__.split(".")[0]) < 77:
        return f"setuptools {setuptools.__version__} is too old for mypyc here: pip install 'setuptools>=77'"
    return None


def _source(module: str) -> Path:
    """dsa.agent.x -> agent/x.py in this checkout."""
    return ROOT / "agent" / (module.rpartition(".")[2] + ".py")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build() -> int:
    if (why := _missing()) is not None:
        return _fail(why)
    from mypyc.build import mypycify
    from setuptools import Distribution

    # Module names come from the paths, and --inplace writes beside them: build in the namespace's
    # link tree (tools/typecheck.py), whose dsa/agent is a link to agent/, so the modules are
    # named dsa.agent.* and land in agent/.
    BUILD.mkdir(parents=True, exist_ok=True)
    tree = BUILD / "tree"
    shutil.rmtree(tree, ignore_errors=True)
    tree.mkdir()
    link_tree(tree)
    os.chdir(tree)
    paths = [m.replace(".", "/") + ".py" for m in FIRMWARE_CORE]
    exts = mypycify(["--config-file", str(ROOT / "pyproject.toml"), "--no-warn-unused-configs", *paths],
                    opt_level="3", target_dir=str(BUILD / "c"), group_name=GROUP)
    # A bare Distribution, not setup(): setup() would read this project's pyproject.toml.
    dist = Distribution({"name": "dsa-native", "ext_modules": exts})
    cmd = dist.get_command_obj("build_ext")
    cmd.inplace = True
    cmd.build_temp = str(BUILD / "temp")
    dist.run_command("build_ext")
    manifest = {m: _sha(_source(m)) for m in FIRMWARE_CORE}
    tmp = ROOT / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    tmp.replace(ROOT / MANIFEST)
    print(f"native: compiled {len(paths)} modules: {', '.join(FIRMWARE_CORE)}", file=sys.stderr)
    return 0


def clean() -> int:
    removed = 0
    pkg = ROOT / "agent"
    for so in sorted(pkg.glob("*.so")):
        so.unlink()
        removed += 1
    (ROOT / MANIFEST).unlink(missing_ok=True)
    shutil.rmtree(BUILD, ignore_errors=True)
    print(f"native: removed {removed} compiled modules", file=sys.stderr)
    return 0


def status() -> dict[str, str]:
    """Module -> 'interpreted', 'compiled' or 'compiled, STALE (...)', as `import` would load it."""
    try:
        built: dict[str, str] = json.loads((ROOT / MANIFEST).read_text())
    except (OSError, ValueError):
        built = {}
    compiled = set(compiled_firmware_modules(ROOT / "agent"))  # what `dsa` warns about
    out = {}
    for mod in FIRMWARE_CORE:
        src = _source(mod)
        if src.stem not in compiled:
            out[mod] = "interpreted"
        elif built.get(mod) == _sha(src):
            out[mod] = "compiled"
        else:
            out[mod] = "compiled, STALE (source changed since the build: build or clean)"
    return out


def show() -> int:
    states = status()
    for mod, state in states.items():
        print(f"{mod:24s} {state}")
    kinds = set(states.values())
    print("firmware: " + ("interpreted" if kinds == {"interpreted"} else "compiled" if kinds == {"compiled"} else "MIXED"))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("action", choices=("build", "clean", "status"))
    a = ap.parse_args(argv)
    return {"build": build, "clean": clean, "status": show}[a.action]()


if __name__ == "__main__":
    sys.exit(main())
