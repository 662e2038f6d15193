"""Plugins: behaviours, scenarios, shapes, radio models, adversaries and per-tick metrics, found
by name through Python entry points (docs/plugins.md; CONTRIBUTING.md section 4.4).

    registry("behaviour").names()        # ['ke', 'rw', 'sf', ...every installed plugin's]
    registry("behaviour").load("rw")     # the object the entry point names, imported once
    registry("behaviour").info("rw")     # PluginInfo(name, kind, distribution, version, value)

Rules:
1. One entry-point group per kind (GROUPS). The built-ins register the same way, in the
   ``[project.entry-points."dsa.behaviours"]`` (...) tables of dsa-swarm's own pyproject.toml;
   nothing registers itself by being imported.
2. Discovery is lazy and happens once per process: the first look-up of any kind reads the
   installed distributions' entry points (importlib.metadata: the only I/O of this module).
   Names are sorted, and entry points of one name by distribution, so listings, messages and
   choices never depend on the order of sys.path or of the file system. refresh() forgets it
   all (tests that install a plugin at run time).
3. A name is imported only when it is loaded, once; the object is cached. Only names and
   metadata are read before that, so `dsa plugins` and the CLI's choices import no plugin.
4. Errors, one line each: an unknown name is a SettingsError that lists the known ones; a
   name registered by two distributions is a SettingsError that names both (uninstall one);
   an entry point that does not import, or names an object that is not of its kind, is a
   PluginError naming the plugin and its distribution.
5. Pure: stdlib only, no clock, no environment; agent/, world/ and deploy/ all use it.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from .errors import PluginError, SettingsError

GROUPS: dict[str, str] = {
    "behaviour": "dsa.behaviours",
    "scenario": "dsa.scenarios",
    "shape": "dsa.shapes",
    "radio_model": "dsa.radio_models",
    "adversary": "dsa.adversaries",
    "metric": "dsa.metrics",
}
"""Kind -> entry-point group, in the order `dsa plugins` lists them."""
HOME = "dsa-swarm"
"""The distribution of the built-ins (this project)."""
UNKNOWN_DIST = "unknown"
"""The distribution of an entry point whose metadata names none."""

T = TypeVar("T")


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin, from its distribution's metadata (nothing imported)."""

    name: str
    kind: str
    """A key of GROUPS: behaviour, scenario, shape, radio_model, adversary or metric."""
    distribution: str
    """The distribution that registers it, e.g. "dsa-swarm" for the built-ins."""
    version: str
    value: str
    """What the entry point names: "module:attribute"."""

    @property
    def noun(self) -> str:
        return _noun(self.kind)

    @property
    def label(self) -> str:
        """How messages name it: "behaviour 'rw' (dsa-swarm 0.1.0)"."""
        return f"{self.noun} '{self.name}' ({self.distribution} {self.version})"

    def as_dict(self) -> dict[str, str]:
        return {"name": self.name, "kind": self.kind, "distribution": self.distribution, "version": self.version,
                "value": self.value}


def _noun(kind: str) -> str:
    return kind.replace("_", " ")


_scan: dict[str, list[tuple[PluginInfo, md.EntryPoint]]] | None = None
"""group -> (info, entry point), sorted by (name, distribution); None before the first look-up."""


def _dist_of(ep: md.EntryPoint) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return UNKNOWN_DIST, ""
    name = dist.metadata["Name"] if dist.metadata is not None else None
    return str(name or UNKNOWN_DIST), str(dist.version or "")


def _discover() -> dict[str, list[tuple[PluginInfo, md.EntryPoint]]]:
    """Every entry point of our groups, once per process (rule 2)."""
    global _scan
    if _scan is None:
        kinds = {group: kind for kind, group in GROUPS.items()}
        found: dict[str, list[tuple[PluginInfo, md.EntryPoint]]] = {g: [] for g in kinds}
        everything = md.entry_points()
        for group, kind in kinds.items():
            for ep in everything.select(group=group):
                dist, version = _dist_of(ep)
                found[group].append((PluginInfo(ep.name, kind, dist, version, ep.value), ep))
        for entries in found.values():
            entries.sort(key=lambda e: (e[0].name, e[0].distribution, e[0].value))
        _scan = found
    return _scan


class Registry(Mapping[str, T]):
    """The plugins of one kind, by name: a read-only Mapping from name to loaded object.

    ``name in r`` and iteration read names only; ``r[name]`` and :meth:`load` import (rule 3).
    ``check(obj)`` (the owning module's) returns why a loaded object is not of this kind, or
    None; an object that fails it is a PluginError.
    """

    def __init__(self, kind: str, check: Callable[[Any], str | None] | None = None) -> None:
        if kind not in GROUPS:
            raise ValueError(f"unknown plugin kind {kind!r}: {', '.join(GROUPS)}")
        self.kind = kind
        self.group = GROUPS[kind]
        self.noun = _noun(kind)
        self._check = check
        self._loaded: dict[str, T] = {}
        _REGISTRIES.append(self)

    # --- names and metadata (nothing imported) --------------------------------------------

    def _entries(self) -> list[tuple[PluginInfo, md.EntryPoint]]:
        return _discover()[self.group]

    def names(self) -> list[str]:
        """Every registered name, sorted (a name registered twice is listed once)."""
        return sorted({info.name for info, _ in self._entries()})

    def infos(self) -> list[PluginInfo]:
        """Every registration, sorted by name, then distribution (a clash shows both)."""
        return [info for info, _ in self._entries()]

    def info(self, name: str) -> PluginInfo:
        """The plugin registered under ``name``; SettingsError if none or two (rule 4)."""
        return self._entry(name)[0]

    def _entry(self, name: str) -> tuple[PluginInfo, md.EntryPoint]:
        found = [e for e in self._entries() if e[0].name == name]
        if not found:
            raise SettingsError(self.unknown(name))
        if len(found) > 1:
            who = " and ".join(f"{i.distribution} {i.version} ({i.value})" for i, _ in found)
            raise SettingsError(f"{self.noun} '{name}' is registered by {who}: uninstall one of them")
        return found[0]

    def unknown(self, name: str) -> str:
        """The one-line message for an unknown name."""
        names = self.names()
        if not names:
            return (f"unknown {self.noun} '{name}': no {self.noun} is registered at all (entry-point group "
                    f"{self.group}): is {HOME} installed? `pip install -e .` in a checkout refreshes its entry points")
        return f"unknown {self.noun} '{name}': choose from {', '.join(names)}"

    def check_name(self, name: str) -> str:
        """``name`` if it is registered (once), else the SettingsError; imports nothing."""
        self._entry(name)
        return name

    def label(self, name: str) -> str:
        """How messages name the plugin ``name``: with its distribution where it is registered."""
        found = [i for i, _ in self._entries() if i.name == name]
        return found[0].label if len(found) == 1 else f"{self.noun} '{name}'"

    # --- loading --------------------------------------------------------------------------

    def load(self, name: str) -> T:
        """The object registered under ``name``, imported once (rules 3 and 4)."""
        try:
            return self._loaded[name]
        except KeyError:
            pass
        info, ep = self._entry(name)
        try:
            obj = ep.load()
        except Exception as exc:  # any failure of a plugin's import is named in one line
            raise PluginError(info.label, f"failed to import {info.value}: {type(exc).__name__}: {exc}") from exc
        if self._check is not None:
            problem = self._check(obj)
            if problem:
                raise PluginError(info.label, f"{info.value} {problem}")
        self._loaded[name] = obj
        return obj

    # --- Mapping ---------------------------------------------------------------------------

    def __getitem__(self, name: str) -> T:
        return self.load(name)

    def get(self, name: str, default: Any = None) -> Any:  # the Mapping's, without importing an unknown name
        return self.load(name) if name in self else default

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and any(info.name == name for info, _ in self._entries())

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self.names())})"

    def forget(self) -> None:
        """Drop the loaded objects (refresh() calls it)."""
        self._loaded.clear()


_REGISTRIES: list[Registry[Any]] = []


def refresh() -> None:
    """Forget the discovered entry points and every loaded object: the next look-up scans the
    installed distributions again (after a plugin was installed at run time, in tests)."""
    global _scan
    _scan = None
    importlib.invalidate_caches()  # the finders' caches of sys.path entries, importlib.metadata's too
    for r in _REGISTRIES:
        r.forget()


def registry(kind: str) -> Registry[Any]:
    """The registry of a kind that no module owns yet (`dsa plugins` lists every kind without
    importing the modules that own them)."""
    mine = [r for r in _REGISTRIES if r.kind == kind]
    checked = [r for r in mine if r._check is not None]
    return (checked or mine or [Registry(kind)])[0]


def all_plugins() -> list[PluginInfo]:
    """Every registered plugin of every kind, in GROUPS order, then by name and distribution."""
    scan = _discover()
    return [info for group in GROUPS.values() for info, _ in scan[group]]


AGENT_KINDS = ("behaviour", "shape", "adversary")
"""The kinds a robot's firmware loads (the others are the world's)."""


def describe(kind: str, name: str, **extra: Any) -> dict[str, Any]:
    """How a run config names a plugin it uses: kind, name, distribution, version (and ``extra``)."""
    info = registry(kind).info(name)
    return {"kind": kind, "name": name, "distribution": info.distribution, "version": info.version, **extra}


def check_installed(needed: Any, robots: Any = None, kinds: tuple[str, ...] = AGENT_KINDS) -> None:
    """Every plugin of ``kinds`` a run config names (``describe``'s records) is installed here,
    from the same distribution at the same version; else a SettingsError in one line that names
    the distribution to install. A record with ``robots`` concerns only those robots: it is
    checked when ``robots`` (these robots) is None or shares one."""
    mine = None if robots is None else set(robots)
    for need in needed or ():
        kind, name = str(need.get("kind", "")), str(need.get("name", ""))
        if kind not in kinds:
            continue
        if mine is not None and need.get("robots") and not mine & set(need["robots"]):
            continue
        dist, version = str(need.get("distribution", UNKNOWN_DIST)), str(need.get("version", ""))
        want = f"{_noun(kind)} '{name}' from {dist}" + (f" {version}" if version else "")
        pin = f"'{dist}=={version}'" if version else dist
        here = [i for i in registry(kind).infos() if i.name == name]
        if not here:
            raise SettingsError(f"this run needs {want}, which is not installed here: pip install {pin}")
        got = here[0]
        if len(here) > 1 or got.distribution != dist:
            who = " and ".join(f"{i.distribution} {i.version}" for i in here)
            raise SettingsError(f"this run needs {want}, but here '{name}' comes from {who}: pip install {pin}")
        if version and got.version != version:
            raise SettingsError(f"this run needs {want}, but {dist} {got.version} is installed here: pip install {pin}")
