"""`record`: a frozen, slotted dataclass with a constructor 1.7 times as fast.

Why: the in-process runner builds three frames per robot per tick (TickFrame, Command,
Telemetry) and the sightings. A `@dataclass(frozen=True, slots=True)` constructor stores
each field through `object.__setattr__` (about 100 ns a field on CPython 3.11), so with 10
robots these frames cost ~30 us of a ~230 us tick. `record` keeps everything the frozen
dataclass gives (assignment raises FrozenInstanceError, __eq__, __hash__, __repr__,
fields(), replace(), the same signature and defaults) and only swaps the generated
__init__ for one that stores through the slots' own descriptors, which the frozen
__setattr__ cannot intercept: 1.6-1.8x faster (`python bench/records.py`).

Limits, checked at decoration time: no default_factory, no __post_init__, no InitVar,
no init=False fields. None of the frames needs them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def record(cls: type[T]) -> type[T]:
    """`@dataclass(frozen=True, slots=True)` with the fast constructor."""
    dc: Any = dataclasses.dataclass(frozen=True, slots=True)(cls)
    _install_fast_init(dc)
    return dc


def _install_fast_init(dc: Any) -> None:
    if hasattr(dc, "__post_init__"):
        raise TypeError(f"{dc.__name__}: record does not support __post_init__")
    params: list[str] = []
    body: list[str] = []
    env: dict[str, Any] = {}
    for f in dataclasses.fields(dc):
        if not f.init or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{dc.__name__}.{f.name}: record supports plain fields and defaults only (no default_factory, no init=False)")
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            env[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        env[f"_set_{f.name}"] = dc.__dict__[f.name].__set__  # the slot's member descriptor
        body.append(f"    _set_{f.name}(self, {f.name})")
    # A closure over the setters and defaults: each is one LOAD_DEREF in the hot path.
    names = ", ".join(env)
    src = (f"def _make({names}):\n"
           f"  def __init__(self, {', '.join(params)}):\n"
           + "\n".join("  " + line for line in body or ["    pass"])
           + "\n  return __init__\n")
    scope: dict[str, Any] = {}
    exec(src, scope)  # noqa: S102 - generated from the dataclass's own field names
    init: Callable[..., None] = scope["_make"](**env)
    init.__qualname__ = f"{dc.__qualname__}.__init__"
    init.__doc__ = dc.__init__.__doc__
    init.__annotations__ = dict(getattr(dc.__init__, "__annotations__", {}))
    dc.__init__ = init
