"""`Generator.integers(n)`, bit for bit, from Python and from inside the compiled kernels.

Why: the firmware draws a random factor and a random peer every t_message. numpy's
`Generator.integers(n)` spends about 11,000 machine instructions a call on argument handling
(dtype lookup, two array conversions, a lock, a numpy scalar result) around a few dozen of
actual work, and a kernel cannot call it at all: a batched step that had to come back to
Python for each due robot's draws paid a Python loop over them every tick. So the draws
are done here, on each robot's own numpy Generator, exactly as numpy does them.

What numpy does (numpy/random/src/distributions/distributions.c, since numpy 1.17): for a
bound n <= 2**32, one 32-bit draw x (PCG64's next_uint32: the low half of a 64-bit output,
the high half kept in the bit generator's state for the next 32-bit draw), then Lemire's
multiply-and-reject, m = x * n, accept unless (m mod 2**32) < (2**32 - n) mod n, result
m >> 32. 64-bit draws (uniform, normal) never touch the kept half, so they interleave freely.
A bound above 2**32 (never in the firmware) or another bit generator goes to numpy itself.

Rules:
1. The stream stays where numpy keeps it. A robot's PCG64 state is its bit generator's C
   struct; `next_uint32(fn, state)` calls numpy's own next_uint32 through the function
   address and the state address of its `bit_generator.ctypes` interface (`stream`). So a
   draw in a kernel and a draw in Python consume the one stream, the kept half included,
   with nothing to copy or write back.
2. `below` is a kernel (agent/jit.py), the one Lemire loop: the batched step's kernels call
   it, and so does Firmware.step (through BoundedDraws). `next_uint32` is a native
   (agent/jit.py rule 6): a ctypes call when interpreted, a call through the pointer when
   compiled.
3. A stream's addresses are good while its Generator lives: whoever holds them (a Swarm)
   holds the Generators too (each robot's Firmware.rng), and a copy takes its own copies'
   (BoundedDraws.__reduce__, Swarm.__setstate__). numpy's lock is not taken: a robot's
   generator is drawn on by its own firmware only, one step at a time.

The firmware's draws are spelled out here on purpose too: a C port on a DOTS robot needs
exactly this to reproduce the same runs. tests/test_draws.py checks it against numpy.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

import numpy as np

from .jit import kernel, native

_MASK32 = 0xFFFF_FFFF
_U32_OF_STATE = ctypes.CFUNCTYPE(ctypes.c_uint32, ctypes.c_void_p)
_CALLS: dict[int, Callable[[int], int]] = {}
"""numpy's next_uint32 as a ctypes callable, by function address (one per bit generator type)."""


def _address(fn: Any) -> int:
    return int(ctypes.cast(fn, ctypes.c_void_p).value or 0)


def stream(rng: np.random.Generator) -> tuple[int, int] | None:
    """(next_uint32's function address, the state's address) of a PCG64 generator (rule 1);
    None for another bit generator."""
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64:
        return None
    c = bg.ctypes
    return _address(c.next_uint32), int(c.state_address)


def _call32(fn: int) -> Callable[[int], int]:
    call = _CALLS.get(fn)
    if call is None:
        call = _CALLS[fn] = _U32_OF_STATE(fn)
    return call


def _compiled_next_uint32() -> Callable:
    """next_uint32's compiled form: load the function pointer and call it on the state."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def call(typingctx, fn, state):
        if not (isinstance(fn, types.Integer) and isinstance(state, types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.IntType(32), [i8p])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(f, [builder.inttoptr(args[1], i8p)])
        return types.uint32(fn, state), codegen
    return call


@native(_compiled_next_uint32)
def next_uint32(fn, state):
    """numpy's next_uint32 of the stream `state` (rule 1)."""
    return _call32(int(fn))(int(state))


@kernel
def below(fn, state, n):
    """A uniform integer in [0, n) from the stream, 1 <= n <= 2**32: int(rng.integers(n))."""
    if n == 1:
        return 0  # numpy draws nothing for a single value
    m = np.uint64(next_uint32(fn, state)) * np.uint64(n)
    if (m & np.uint64(_MASK32)) < np.uint64(n):
        threshold = np.uint64(((1 << 32) - n) % n)
        while (m & np.uint64(_MASK32)) < threshold:
            m = np.uint64(next_uint32(fn, state)) * np.uint64(n)
    return np.int64(m >> np.uint64(32))


class BoundedDraws:
    """Draws in [0, n) from `rng`, exactly as `int(rng.integers(n))` would give them: the
    kernel `below` on its stream (compiled, a call from Python costs less than numpy's
    argument handling), numpy itself for another bit generator or a bound past 2**32."""

    __slots__ = ("_fallback", "_fn", "_rng", "_state")

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._fallback = rng.integers
        s = stream(rng)
        self._fn, self._state = s if s is not None else (0, 0)

    def __reduce__(self) -> tuple:
        """A copy or a pickle draws from the copy of the generator (the addresses are this one's)."""
        return BoundedDraws, (self._rng,)

    def below(self, n: int) -> int:
        """A uniform integer in [0, n), n >= 1."""
        if not self._fn or not 1 <= n <= 1 << 32:
            return int(self._fallback(n))
        return int(below(self._fn, self._state, n))
