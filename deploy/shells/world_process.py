"""The world process: `serve()`, which `dsa world` and `dsa run` call (their flags are
deploy/cli/world.py's and deploy/cli/server_flags.py's). Signals, the start line and the
progress line live here; the server (deploy/shells/world_server.py) only moves frames and
decides when to step.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

from dsa.protocol.errors import Interrupted
from dsa.shells.server_settings import ServerSettings
from dsa.shells.world_server import Progress, WorldServer
from dsa.world.coordinator import ranges


def announce_start(server: WorldServer, note: Callable[[str], None] | None = None) -> None:
    """One stderr line when tick 0 starts: who joined, who is absent (through ``note``, e.g. a
    progress bar's write, so the bar is not garbled)."""
    n, j = len(server.ids), len(server.coord.joined)
    absent = f" (absent: {ranges(server.coord.absent_at_start)}; they join when their agents appear)" \
        if server.coord.absent_at_start else ""
    msg = f"world: starting, {j} of {n} robots joined in {server.wall_join:.1f} s{absent}"
    if note is not None:
        note(msg)
    else:
        print(msg, file=sys.stderr, flush=True)


def serve(world: Any, settings: ServerSettings, run_config: dict[str, Any],
          progress: Callable[[Progress], None] | None = None,
          on_start: Callable[[WorldServer], None] | None = None) -> dict[str, Any]:
    """Run one world over Zenoh to the end and return its report. SIGTERM acts like Ctrl-C;
    the session is closed on every exit path."""
    old = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: Any) -> None:
        raise Interrupted(signum)

    in_main = _in_main_thread() and old in (signal.SIG_DFL, None)  # else the caller handles it
    if in_main:
        signal.signal(signal.SIGTERM, on_term)
    try:
        with WorldServer(world, settings, run_config) as server:
            return server.run(progress, on_start=on_start if on_start is not None else announce_start)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()
