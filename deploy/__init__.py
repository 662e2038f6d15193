"""`dsa`: the DSA swarm emulator, and the package every part of it installs under.

The folders of the checkout install as one namespace (pyproject.toml, package-dir): deploy/ is
this package, the composition root (the command line, the runners, the process shells, the
experiments) and the Python API; agent/ is `dsa.agent` (the firmware), world/ is `dsa.world`
(physics, sensing, radio, metrics, the tick coordinator) and protocol/ is `dsa.protocol`
(frames, wire bytes, keys).

The Python API (docs/api.md; implemented in deploy/api.py and deploy/result.py):

    import dsa
    s = dsa.settings(robots=10, duration=120, seed=3)   # RunSettings, checked as `dsa sim` checks
    r = dsa.simulate(s)                                  # Result: r.t_conv_s, r.timeseries["r_error"]
    r = dsa.launch(s)                                    # the same run, one process per robot over Zenoh
    sw = dsa.sweep({"robots": 10}, grid={"t_message": [0.05, 0.1]}, seeds=5)   # SweepResult

Rule: nothing is imported here. The names above are looked up on first use (PEP 562 module
``__getattr__``), so a robot's slim install imports `dsa.agent` without the emulator's
dependencies (numpy is all the firmware needs). This module stays valid Python 3.10.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dsa.api import launch as launch
    from dsa.api import load_config as load_config
    from dsa.api import settings as settings
    from dsa.api import simulate as simulate
    from dsa.api import sweep as sweep
    from dsa.protocol.errors import SettingsError as SettingsError
    from dsa.result import Result as Result
    from dsa.result import SweepResult as SweepResult
    from dsa.settings import RunSettings as RunSettings

_LAZY = {
    "simulate": "dsa.api",
    "launch": "dsa.api",
    "sweep": "dsa.api",
    "load_config": "dsa.api",
    "Result": "dsa.result",
    "SweepResult": "dsa.result",
    "RunSettings": "dsa.settings",
    "SettingsError": "dsa.protocol.errors",
}
"""Public name -> the module that defines it, imported on first use."""

__all__ = ["Result", "RunSettings", "SettingsError", "SweepResult", "__version__", "launch", "load_config",
           "settings", "simulate", "sweep"]


def __getattr__(name: str) -> Any:
    if name == "settings":
        # the submodule deploy/settings.py, which is callable: dsa.settings(**kw) builds RunSettings
        # (importing it makes it this package's attribute `settings` anyway; see _CallableModule there)
        return importlib.import_module("dsa.settings")
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("dsa-swarm")
        except PackageNotFoundError:
            return "unknown"
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later look-ups do not come here again
        return value
    raise AttributeError(f"module 'dsa' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*__all__, *(n for n in globals() if n.startswith("__"))})
