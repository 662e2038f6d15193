"""How the world process runs over Zenoh: its settings and their checks.

What the World core does not know (the clock discipline, the join, the Zenoh session) lives
here; `dsa world` and `dsa run` build the same ServerSettings from the same flags
(deploy/cli/server_flags.py).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dsa.protocol import keys
from dsa.protocol import seal as sealing
from dsa.protocol.errors import SettingsError
from dsa.shells import session as zs
from dsa.shells.world_security import WorldSecurity

MAX_DURATION_S = 86_400.0
"""The longest run [s, simulated] a command accepts: one day (5.2 million ticks at 60 Hz)."""
MIN_LEASE_MS = 100
_ENDPOINT_RE = re.compile(r"(tcp|udp|tls|quic|ws|unixsock-stream)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):([0-9]{1,5})")


def check_endpoint(ep: str, flag: str = "--zenoh-listen") -> str:
    """A Zenoh locator such as tcp/127.0.0.1:7447, or SettingsError in one line."""
    m = _ENDPOINT_RE.fullmatch(str(ep))
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise SettingsError(f"{flag} {ep!r} is not a Zenoh endpoint: use PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    return ep


def check_duration(v: Any, flag: str = "--duration") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise SettingsError(f"{flag} must be a positive number of seconds, not {v!r}")
    if v > MAX_DURATION_S:
        raise SettingsError(f"{flag} {v:g} s is more than the {MAX_DURATION_S:g} s (one day) a run may last: "
                            "run it in parts")
    return float(v)


def secret_from(path: str | None, env: Mapping[str, str] | None = None) -> bytes:
    """The swarm secret: from FILE (--secret-file), else $DSA_SECRET, else b"" (none)."""
    env = os.environ if env is None else env
    if path:
        try:
            with open(path, "rb") as fh:
                return sealing.parse_secret(fh.read())
        except OSError as exc:
            raise SettingsError(f"--secret-file {path}: {exc.strerror}") from None
        except ValueError as exc:
            raise SettingsError(f"--secret-file {path}: {exc}") from None
    text = env.get(sealing.SECRET_ENV, "")
    if text.strip():
        try:
            return sealing.parse_secret(text)
        except ValueError as exc:
            raise SettingsError(f"${sealing.SECRET_ENV}: {exc}") from None
    return b""

CLOCKS = ("lockstep", "realtime")
"""How the world decides when to step (ServerSettings.clock)."""


@dataclass(frozen=True)
class ServerSettings:
    """How the world process runs (what the World core does not know)."""

    swarm: str = keys.DEFAULT_SWARM
    clock: str = "lockstep"
    """lockstep | realtime."""
    duration: float = 120.0
    """Simulated time to run [s]."""
    join_timeout: float = 60.0
    """Wait at most this long [s, wall] for every robot's agent before tick 0."""
    require_all: bool = False
    """Fail (SettingsError) instead of starting when not every agent joined in time."""
    cmd_timeout: float = 5.0
    """Lockstep: wait at most this long [s, wall] for a robot's Command, then proceed."""
    mode: str = "router"
    """router: host the Zenoh router in this process; client: join the routers in connect."""
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    lease_ms: int | None = None
    progress_every: float = 0.25
    """Wall-clock interval between progress callbacks [s]."""
    seal: bool = True
    """Seal every frame (protocol/seal.py); off only to measure what sealing costs."""
    secret: bytes = field(default=b"", repr=False)
    """The swarm secret the seals are keyed with (b"": unauthenticated, see protocol/seal.py)."""
    security: WorldSecurity | None = None
    """--tls DIR: mutual TLS and access control (deploy/shells/world_security.py); None = plain TCP."""
    acl_log: bool = True
    """With TLS: report every message the access control refuses (read from Zenoh's log)."""

    def __post_init__(self) -> None:
        try:
            keys.check_swarm(self.swarm)
        except ValueError as exc:
            raise SettingsError(f"--swarm: {exc}") from None
        if self.clock not in CLOCKS:
            raise SettingsError(f"unknown clock {self.clock!r}: choose lockstep or realtime")
        for name in ("duration", "join_timeout", "cmd_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SettingsError(f"{name} must be a number >= 0, not {v!r}")
        if self.cmd_timeout <= 0:
            raise SettingsError("cmd_timeout must be > 0")
        if self.mode not in ("router", "client", "peer"):
            raise SettingsError(f"zenoh mode {self.mode!r} must be router, client or peer")
        if self.duration > MAX_DURATION_S:
            check_duration(self.duration)
        if self.lease_ms is not None and not MIN_LEASE_MS <= self.lease_ms <= 3_600_000:
            raise SettingsError(f"--lease-ms {self.lease_ms} must be between {MIN_LEASE_MS} and 3600000 ms")
        for ep in self.listen:
            check_endpoint(ep, "--zenoh-listen")
        for ep in self.connect:
            check_endpoint(ep, "--zenoh-connect")

    def session_settings(self) -> zs.SessionSettings:
        sec = self.security
        tls = sec.tls if sec is not None else None
        default = zs.endpoint(proto="tls" if sec is not None else "tcp")
        if self.mode == "router":
            return zs.SessionSettings(mode="router", listen=tuple(self.listen) or (default,),
                                      connect=tuple(self.connect), lease_ms=self.lease_ms, tls=tls,
                                      access_control=sec.access_control if sec is not None else None)
        return zs.SessionSettings(mode=self.mode, listen=tuple(self.listen),
                                  connect=tuple(self.connect) or (default,), lease_ms=self.lease_ms, tls=tls)

    def check_endpoints(self) -> None:
        """SettingsError (one line) if the endpoints and --tls disagree."""
        s = self.session_settings()
        try:
            zs.build_config(s)
        except ValueError as exc:
            raise SettingsError(str(exc)) from None
