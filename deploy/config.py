"""A run's setup written down and read back, and what made a result: run files and provenance.

Rules:
1. A run file is TOML (stdlib tomllib; the robot side on Python 3.10 never reads one) whose
   top-level keys are run settings by their keyword names, the names of `dsa.settings(**kw)`
   (deploy/settings.py rule 1). A metrics.json is a run file too: its "config" holds every
   setting of its run, so `dsa sim --config metrics.json` reruns it.
2. A key that is not a setting is a one-line SettingsError naming it and the closest valid
   one; a value is checked as dsa.settings checks a keyword (settings.check_setting).
3. Every metrics.json records (:func:`provenance`) the fully resolved configuration ("config",
   every setting by name), and under "provenance" the project's version, the plugins'
   distributions and versions, and the code fingerprint.
4. The code fingerprint (:func:`code_fingerprint`) says which code made a result: a SHA-256
   over the bytes of every .py file of the result-deciding sources (RESULT_SOURCES: agent/,
   world/, protocol/, and the two modules of deploy/ that turn settings into a run), in
   sorted order, each behind its path, then the plugins' distributions and versions; the
   same for an editable and a wheel install of the same code. A rerun from a metrics.json
   warns when it differs. The sweep cache does not key on it but on what the code does (a
   canary run, deploy/experiments/canary.py), so that a comment keeps the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dsa.protocol.errors import SettingsError
from dsa.settings import SETTING_NAMES, RunSettings, check_setting, options_of, unknown_setting

DISTRIBUTION = "dsa-swarm"
CORES = ("agent", "world", "protocol")
"""The pure cores (sub-packages of dsa): every .py file of each decides results."""
DEPLOY_SOURCES = ("settings.py", "runners/inprocess.py")
"""The modules of deploy/ (the package dsa itself) that decide results: the settings' defaults
and presets, and the run loop. The rest of deploy/ (the CLI, the shells, the experiments'
plots) does not; a change of run_one's own logic bumps CACHE_VERSION by hand."""
PROVENANCE_KEYS = ("config", "config_exact", "provenance")
"""The fields :func:`provenance` adds to a result object."""


# --- run files --------------------------------------------------------------------------------


def read_run_file(path: str | Path) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """(the settings of a run file by keyword, checked; the provenance it recorded, if a metrics.json).

    ``FILE.toml``: the top-level keys are settings (rule 1). ``FILE.json``: a metrics.json
    (its "config") or a flat object of settings. SettingsError in one line otherwise."""
    p = Path(path)
    text = _read(p)
    if p.suffix == ".toml":
        import tomllib

        try:
            data: Any = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SettingsError(f"run file {p}: not valid TOML: {exc}") from None
    elif p.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SettingsError(f"run file {p}: not valid JSON: {exc}") from None
    else:
        raise SettingsError(f"run file {p}: give a .toml run file or a run's metrics.json")
    if not isinstance(data, dict):
        raise SettingsError(f"run file {p}: must hold an object of settings, not {type(data).__name__}")
    recorded = None
    if "config" in data and isinstance(data["config"], dict):  # a result object: metrics.json or --json
        if data.get("config_exact") is False:
            raise SettingsError(f"{p}: its run's settings were changed beyond the run settings (config_exact is "
                                "false), so its config would not rerun it")
        recorded = data.get("provenance") if isinstance(data.get("provenance"), dict) else {}
        data = data["config"]
    return check_settings(data, f" in {p}"), recorded


def _read(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SettingsError(f"run file {p}: no such file") from None
    except IsADirectoryError:
        raise SettingsError(f"run file {p} is a directory: give a .toml file or a metrics.json") from None
    except UnicodeDecodeError:
        raise SettingsError(f"run file {p}: not UTF-8 text") from None
    except OSError as exc:
        raise SettingsError(f"run file {p}: cannot read it ({exc.strerror or exc})") from None


def check_settings(data: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """Settings by keyword name, each checked (rule 2); ``where`` names the file in messages."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        if k not in SETTING_NAMES:
            raise SettingsError(unknown_setting(k, where))
        out[k] = check_setting(k, v)
    return out


def differs_from_here(recorded: Mapping[str, Any] | None) -> str | None:
    """Why a rerun of a recorded result may not give the same bits here, or None (same code)."""
    if not recorded:
        return None
    here = {"code": code_fingerprint(), "version": project_version()}
    changed = [f"{k} {recorded.get(k)} -> {here[k]}" for k in ("version", "code") if recorded.get(k) != here[k]]
    if not changed:
        return None
    return f"the run was recorded by other code ({', '.join(changed)}): the rerun may differ"


# --- provenance -------------------------------------------------------------------------------


def provenance(settings: RunSettings) -> dict[str, Any]:
    """The fields every result object and metrics.json carries about how it was made (rule 3)."""
    config, exact = options_of(settings)
    out: dict[str, Any] = {"config": config}
    if not exact:
        out["config_exact"] = False
    out["provenance"] = {"version": project_version(), "plugins": plugin_versions(), "code": code_fingerprint()}
    return out


def with_provenance(summary: Mapping[str, Any], settings: RunSettings) -> dict[str, Any]:
    """A result object with its provenance (kept as it is if it has one already)."""
    if "config" in summary:
        return dict(summary)
    return {**summary, **provenance(settings)}


def project_version() -> str:
    import importlib.metadata as md

    try:
        return md.version(DISTRIBUTION)
    except md.PackageNotFoundError:
        return "unknown"


def plugin_versions() -> dict[str, str]:
    """Every distribution that registers a plugin (an entry point of a `dsa.*` group) -> its version.

    From the plugin registry (protocol/plugins.py) where it is installed, else from the entry
    points; read once per process, like the registry (its refresh() reads them again)."""
    try:
        from dsa.protocol import plugins
    except ImportError:
        plugins = None  # type: ignore[assignment]
    if plugins is not None and hasattr(plugins, "all_plugins"):
        return dict(sorted({p.distribution: p.version for p in plugins.all_plugins()}.items()))
    return dict(_entry_point_versions())


_EP_VERSIONS: tuple[tuple[str, str], ...] | None = None


def _entry_point_versions() -> tuple[tuple[str, str], ...]:
    global _EP_VERSIONS
    if _EP_VERSIONS is None:
        import importlib.metadata as md

        found: dict[str, str] = {}
        eps = md.entry_points()
        for ep in (ep for group in eps.groups if group.startswith("dsa.") for ep in eps.select(group=group)):
            dist = getattr(ep, "dist", None)
            name = str(dist.metadata["Name"]) if dist is not None and dist.metadata is not None else "unknown"
            found[name] = str(dist.version) if dist is not None else ""
        _EP_VERSIONS = tuple(sorted(found.items()))
    return _EP_VERSIONS


# --- the code fingerprint ---------------------------------------------------------------------


def result_sources(package_dir: Path | None = None) -> list[tuple[str, Path]]:
    """(name, path) of every result-deciding source (rule 4), sorted by name.

    Names are relative to the package dsa (agent/firmware.py, settings.py, ...), so an editable
    and a wheel install of the same code have the same list. ``package_dir``: a folder laid out as
    the wheel installs (dsa/ with agent/, world/, protocol/ inside); default: where each package
    is imported from (in a checkout the cores are beside deploy/, not in it)."""
    root = Path(__file__).resolve().parent if package_dir is None else Path(package_dir)
    out: list[tuple[str, Path]] = []
    for core in CORES:
        where = _core_dir(core) if package_dir is None else root / core
        files = sorted(where.rglob("*.py"))
        if not files:
            raise RuntimeError(f"no sources of dsa.{core} in {where}: the code fingerprint would be blind to them")
        out += [(f"{core}/{p.relative_to(where).as_posix()}", p) for p in files if "__pycache__" not in p.parts]
    out += [(name, root / name) for name in DEPLOY_SOURCES if (root / name).is_file()]
    return sorted(out)


def _core_dir(core: str) -> Path:
    """The folder of the package dsa.<core>, found without importing it."""
    import importlib.util

    spec = importlib.util.find_spec(f"dsa.{core}")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"dsa.{core} is not installed")
    return Path(next(iter(spec.submodule_search_locations))).resolve()


_MEMO: dict[Any, str] = {}


def code_fingerprint(sources: Sequence[tuple[str, Path]] | None = None,
                     plugins: Mapping[str, str] | None = None) -> str:
    """The fingerprint of the code that decides results (rule 4): 16 hex digits of a SHA-256.

    Memoised on the files' names, sizes and modification times, so a sweep can ask once per
    spec; a file edited since is hashed again."""
    files = result_sources() if sources is None else list(sources)
    plug = plugin_versions() if plugins is None else dict(plugins)
    stamp = (tuple((name, _stat(p)) for name, p in files), tuple(sorted(plug.items())))
    hit = _MEMO.get(stamp)
    if hit is not None:
        return hit
    h = hashlib.sha256()
    for name, p in files:
        data = p.read_bytes()
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    h.update(json.dumps(sorted(plug.items())).encode())
    digest = h.hexdigest()[:16]
    _MEMO.clear()  # one entry: the code as it is now
    _MEMO[stamp] = digest
    return digest


def _stat(p: Path) -> tuple[int, int]:
    st = os.stat(p)
    return st.st_size, st.st_mtime_ns
