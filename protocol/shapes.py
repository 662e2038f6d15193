"""DSA-SF target shapes: in_shape(x, y) in the swarm frame [m] (docs/design.md section 6).

Shared by the firmware (the behaviour asks in_shape(p_robot)) and the world (the metric
maps ground truth into each robot's frame and asks the same question), so both sides
agree on what 'inside' means. Pure functions; they accept floats or numpy arrays.
Shapes register under a name with default parameters; an unknown name or parameter is
a one-line SettingsError.

Shapes are plugins (protocol/plugins.py, entry-point group ``dsa.shapes``); the six below
register in dsa-swarm's pyproject.toml like any other. The contract (:class:`ShapeFunction`):
``in_shape(x, y, **params)`` with x, y [m; swarm frame] floats or numpy arrays of one shape,
returning a bool (or an array of bools, elementwise: the world asks for a whole grid and all
robots at once, the firmware for one point); every parameter after x and y is a keyword with
a default (the schedule's ``name:param=value`` sets it); pure (no I/O, no randomness, no
state), and cheap: the firmware asks once a tick.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from .errors import PluginError, SettingsError
from .plugins import HOME, Registry


class ShapeFunction(Protocol):
    """What a ``dsa.shapes`` entry point names (see the module's docstring)."""

    def __call__(self, x: Any, y: Any, **params: float) -> Any: ...


def circle(x, y, r_in: float = 1.7, r_out: float = 2.5):
    """Annulus r_in < r < r_out."""
    r = np.hypot(x, y)
    return (r > r_in) & (r < r_out)


def square_ring(x, y, half_size: float = 1.5, half_width: float = 0.5):
    """Square ring of half-size `half_size` and half-width `half_width`."""
    return np.abs(np.maximum(np.abs(x), np.abs(y)) - half_size) < half_width


def cross(x, y, half_width: float = 0.75, radius: float = 2.5):
    """Diagonal cross |x - y| < w or |x + y| < w, within r < radius."""
    return ((np.abs(x - y) < half_width) | (np.abs(x + y) < half_width)) & (np.hypot(x, y) < radius)


def wavy(x, y, amplitude: float = 0.5, k: float = 2.0, offset: float = 1.5,
         half_width: float = 0.5, half_length: float = 2.0):
    """Two wavy bands |a cos(k x) - y +- offset| < half_width for |x| < half_length."""
    w = amplitude * np.cos(k * x) - y
    return ((np.abs(w + offset) < half_width) | (np.abs(w - offset) < half_width)) & (np.abs(x) < half_length)


def horizontal_bar(x, y, half_width: float = 0.6, half_length: float = 3.0):
    return (np.abs(y) < half_width) & (np.abs(x) < half_length)


def vertical_bar(x, y, half_width: float = 0.6, half_length: float = 3.0):
    return (np.abs(x) < half_width) & (np.abs(y) < half_length)


def _check_shape(obj: Any) -> str | None:
    return None if callable(obj) else "is not a shape: it must be a function in_shape(x, y, **params)"


SHAPES: Registry[ShapeFunction] = Registry("shape", _check_shape)
"""Shapes by name: the ``dsa.shapes`` entry points (the six above and every installed plugin's)."""
DEFAULT_SCHEDULE: tuple[str, ...] = ("circle", "horizontal_bar", "vertical_bar", "wavy", "cross", "square_ring")


def _parameters(fn: Callable[..., Any]) -> tuple[str, ...]:
    """The names of a shape's parameters: those after x and y."""
    code = getattr(fn, "__code__", None)
    if code is not None and not getattr(fn, "__wrapped__", None):
        return tuple(code.co_varnames[2:code.co_argcount + code.co_kwonlyargcount])
    try:
        return tuple(list(inspect.signature(fn).parameters)[2:])
    except (TypeError, ValueError):
        return ()


def shape_function(name: str, params: Mapping[str, float] | None = None) -> Callable[[Any, Any], Any]:
    """The in_shape function of a named shape with its parameters bound; strict on names."""
    fn = SHAPES.load(name)
    params = dict(params or {})
    allowed = _parameters(fn)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise SettingsError(f"shape '{name}' has no parameter {', '.join(unknown)}: use {', '.join(allowed)}")
    if SHAPES.info(name).distribution == HOME:
        return lambda x, y: fn(x, y, **params)
    label = SHAPES.label(name)

    def guarded(x: Any, y: Any) -> Any:  # a plugin's: an exception names it (the callers add robot and tick)
        try:
            return fn(x, y, **params)
        except Exception as exc:
            raise PluginError(label, f"raised {type(exc).__name__}: {exc}") from exc

    return guarded


def parse_schedule(spec: str) -> tuple[tuple[str, tuple[tuple[str, float], ...]], ...]:
    """'circle:r_in=1.5:r_out=2,horizontal_bar' -> ((name, ((param, value), ...)), ...)."""
    out = []
    for part in filter(None, (p.strip() for p in spec.split(","))):
        name, *kvs = part.split(":")
        params = []
        for kv in kvs:
            k, sep, v = kv.partition("=")
            if not sep:
                raise SettingsError(f"shape parameter '{kv}' must look like name=value")
            try:
                params.append((k, float(v)))
            except ValueError:
                raise SettingsError(f"shape parameter {k}={v} is not a number") from None
        shape_function(name, dict(params))  # validate now, fail at start
        out.append((name, tuple(params)))
    return tuple(out)


def schedule_or_default(schedule) -> tuple[tuple[str, tuple[tuple[str, float], ...]], ...]:
    return tuple(schedule) if schedule else tuple((n, ()) for n in DEFAULT_SCHEDULE)


def shape_at(schedule, interval: float, t: float) -> int:
    """Index of the shape in force at shared time t: the schedule cycles every `interval` s."""
    return int(t // interval) % len(schedule)
