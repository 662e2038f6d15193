"""`Generator.integers(n)`, bit for bit, without its per-call overhead.

Why: the firmware draws a random factor and a random peer every t_message, and numpy's
`Generator.integers(n)` spends about 11,000 machine instructions a call on argument handling
(dtype lookup, two array conversions, a lock, a numpy scalar result) around a few dozen of
actual work; with 10 robots that was 4 % of an in-process tick. This does the same work in
a few Python operations on the generator's raw 64-bit output, with the same result and the
same consumption of the stream, so every run stays bit-identical.

What numpy does (numpy/random/src/distributions/distributions.c, since numpy 1.17): for a
bound n <= 2**32, one 32-bit draw x (PCG64's next_uint32: the low half of a 64-bit output,
the high half kept for the next 32-bit draw), then Lemire's multiply-and-reject,
m = x * n, accept unless (m mod 2**32) < (2**32 - n) mod n, result m >> 32. 64-bit draws
(uniform, normal) never touch the kept half, so they interleave freely. A bound above 2**32
(never in the firmware) or another bit generator goes to numpy itself.

The firmware's draws are spelled out here on purpose too: a C port on a DOTS robot needs
exactly this to reproduce the same runs. tests/test_draws.py checks it against numpy.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

_MASK32 = 0xFFFF_FFFF


class BoundedDraws:
    """Draws in [0, n) from `rng`, exactly as `int(rng.integers(n))` would give them."""

    __slots__ = ("_buf", "_fallback", "_raw")

    def __init__(self, rng: np.random.Generator) -> None:
        self._fallback = rng.integers
        self._raw = rng.bit_generator.random_raw if type(rng.bit_generator) is np.random.PCG64 else None
        self._buf = -1
        """The high half of the last 64-bit output, while unused (PCG64's has_uint32/uinteger)."""

    def _next32(self, raw: Callable[[], int]) -> int:
        x = self._buf
        if x >= 0:
            self._buf = -1
            return x
        r = raw()
        self._buf = r >> 32
        return r & _MASK32

    def below(self, n: int) -> int:
        """A uniform integer in [0, n), n >= 1."""
        raw = self._raw
        if raw is None or not 1 <= n <= 1 << 32:
            return int(self._fallback(n))
        if n == 1:
            return 0  # numpy draws nothing for a single value
        m = self._next32(raw) * n
        if m & _MASK32 < n:
            threshold = ((1 << 32) - n) % n
            while m & _MASK32 < threshold:
                m = self._next32(raw) * n
        return m >> 32
