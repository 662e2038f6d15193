"""SIGINT and SIGTERM for the `dsa` commands: stop cleanly, write what there is, never hang.

Rules:
1. Inside :func:`stop_on_signals`, SIGINT and SIGTERM raise protocol.errors.Interrupted in
   the main thread; the command writes its partial result and exits 130 or 143.
2. A watchdog thread learns of the signal through ``signal.set_wakeup_fd`` (written by the C
   handler, so it is seen even while the main thread is stuck in native code, e.g. a sink
   that cannot write to a full disk). If the process has not exited ``grace_s`` after the
   signal, the watchdog says so in one line and ends it with 128 + signum.
3. A signal that lands while the main thread runs a C library's Python callback (pymunk's
   collision callback, through cffi) raises Interrupted there, and cffi does not propagate
   it: it reports it to ``sys.unraisablehook`` and carries on, and the run would end as if
   never stopped. Our hook sees that Interrupted and has a helper thread deliver the signal
   again (``_thread.interrupt_main``), so it is raised at the next point that can propagate
   it (should that be another callback, the hook sends it once more).
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from dsa.protocol.errors import Interrupted

GRACE_S = 30.0
"""Wall seconds a stopping command may take (agents' shutdown included) before the watchdog ends it."""


def _raise(signum: int, frame: object) -> None:
    raise Interrupted(signum)


RESEND_S = 0.01
"""Delay before a swallowed signal is sent again (rule 3): long enough for the main thread to
have left the hook and the callback."""


def _resend(signum: int) -> None:
    threading.Event().wait(RESEND_S)
    _thread.interrupt_main(signal.Signals(signum))


def _redeliver(old_hook: Callable[[Any], object]) -> Callable[[Any], None]:
    """sys.unraisablehook that re-sends a swallowed Interrupted's signal (rule 3)."""

    def hook(u: Any) -> None:
        if isinstance(u.exc_value, Interrupted):
            # from another thread, a moment later: raised here, inside the hook (or the callback
            # it came from), it would be swallowed again
            threading.Thread(target=_resend, args=(u.exc_value.signum,), daemon=True).start()
            return
        old_hook(u)

    return hook


@contextlib.contextmanager
def stop_on_signals(what: str, grace_s: float = GRACE_S) -> Iterator[None]:
    """See the module rules. Only in the main thread; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    r, w = socket.socketpair()
    r.setblocking(True)
    w.setblocking(False)
    old = {s: signal.signal(s, _raise) for s in (signal.SIGINT, signal.SIGTERM)}
    old_hook = sys.unraisablehook
    sys.unraisablehook = _redeliver(old_hook)
    old_fd = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
    done = threading.Event()

    def watch() -> None:
        try:
            data = r.recv(1)
        except OSError:
            return
        if not data or done.is_set():
            return
        if done.wait(grace_s):
            return
        print(f"{what}: still not stopped {grace_s:g} s after signal {data[0]}: exiting now",
              file=sys.stderr, flush=True)
        os._exit(128 + data[0])

    t = threading.Thread(target=watch, name="dsa-signal-watchdog", daemon=True)
    t.start()
    try:
        yield
    finally:
        done.set()
        sys.unraisablehook = old_hook
        signal.set_wakeup_fd(old_fd)
        for s, h in old.items():
            signal.signal(s, h)
        w.close()  # wakes the watchdog (recv returns b"")
        t.join(1.0)
        r.close()
