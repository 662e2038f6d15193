"""The one module that imports zenoh: session configs and open/close.

Rule 1: every config built here turns multicast scouting off, sets the scouting delay to 0
(else opening takes 0.5 s) and, unless told otherwise, listens or connects on 127.0.0.1 only
(the zenoh defaults listen on every interface). Endpoints are Zenoh locators such as
``tcp/127.0.0.1:7447`` or ``tcp/0.0.0.0:7447``.

Rule 3: shared memory is off. Zenoh 1.x maps a 16 MiB segment per peer process that puts a
payload over 3 KiB (our batched frames): a router never unmaps the segment of a killed agent
and its /dev/shm file stays behind, so a long run with agents killed and restarted grew by
16 MiB per restart (bench/soak.py). Our payloads are a few KiB: SHM saves nothing here.

Rule 2: a session is always closed: use :func:`opened` (a context manager), or call
:func:`close` in a ``finally``. Never fork after a session is open (the child hangs); start
other processes with subprocess before, or from a process that has no session.

Rule 3: importing this module changes nothing in the process. Zenoh's thread pools are sized
by ZENOH_RUNTIME, read when the first session opens; :func:`open_session` sets it (see
:data:`RUNTIME`) just before opening, unless the user set it.

Rule 4 (TLS, the block at the end of the settings): with :class:`TLSSettings` a session
speaks only mutual TLS (``tls/HOST:PORT`` endpoints, every other link protocol refused, both
sides show a certificate of the swarm's CA, the server's name is checked, a link closes when
the peer's certificate expires), and a router can carry an ``access_control`` config
(protocol/acl.py builds it). Plain TCP stays the default.

Topology (docs/design.md section 8): one router (the world process by default, mode ``router``)
and client-mode agents. Peer mode makes a full mesh and collapses at ~100 processes.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import stat
import sys
import threading
import time
from collections.abc import Callable, Iterator, MutableMapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from dsa.protocol.errors import SettingsError

RUNTIME = "(" + ", ".join(f"{name}: (worker_threads: 1)" for name in ("app", "acc", "tx", "rx", "net")) + ")"
"""Zenoh's thread pools, one worker each (the default is 2 each): measured on 2 cores, a round
trip costs ~55 us of CPU per side instead of ~140 us, because a message no longer hops
between worker threads. Applied by :func:`use_runtime` when a session opens."""


def use_runtime(environ: MutableMapping[str, str] = os.environ) -> str:
    """Set ZENOH_RUNTIME to :data:`RUNTIME` unless it holds a value; return the value in force.

    Zenoh reads the variable once, when the process opens its first session, so this runs in
    :func:`open_session` just before ``zenoh.open``. A value the user set is kept; an empty one
    is replaced (zenoh panics on it).
    """
    if not environ.get("ZENOH_RUNTIME", "").strip():
        environ["ZENOH_RUNTIME"] = RUNTIME
    return environ["ZENOH_RUNTIME"]


DEFAULT_PORT = 7447
LOOPBACK = "127.0.0.1"


def endpoint(host: str = LOOPBACK, port: int = DEFAULT_PORT, proto: str = "tcp") -> str:
    """A Zenoh locator, e.g. ``tcp/127.0.0.1:7447``."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"  # IPv6
    return f"{proto}/{host}:{int(port)}"


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that is free on ``host`` right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class SessionSettings:
    """What differs between the sessions of one deployment."""

    mode: str = "client"
    """``router`` (the world hosting the router), ``client`` (agents, or a world joining an
    existing router with --connect) or ``peer``."""
    listen: Sequence[str] = ()
    """Endpoints to listen on (a router's default: tcp/127.0.0.1:7447)."""
    connect: Sequence[str] = ()
    """Endpoints to connect to (a client's default: tcp/127.0.0.1:7447)."""
    lease_ms: int | None = None
    """Link lease [ms]: how soon a silent (frozen) peer's link is closed and its liveliness
    tokens vanish. None keeps Zenoh's default (10 s)."""
    connect_timeout_ms: int = 30_000
    """How long a client keeps trying to reach its router when opening [ms]; -1 = forever."""
    extra: dict[str, object] = field(default_factory=dict)
    """Further raw config entries, path -> JSON-able value (e.g. ``{"transport/unicast/lowlatency": True}``)."""
    tls: TLSSettings | None = None
    """Mutual TLS (Rule 3); None = plain TCP."""
    access_control: dict[str, object] | None = None
    """A router's Zenoh ``access_control`` config (protocol/acl.py); None = everything allowed."""


def build_config(s: SessionSettings) -> zenoh.Config:
    """A zenoh.Config for ``s`` (see Rule 1)."""
    if s.mode not in ("router", "client", "peer"):
        raise ValueError(f"zenoh mode {s.mode!r} must be router, client or peer")
    listen = list(s.listen)
    connect = list(s.connect)
    if s.mode == "router" and not listen:
        listen = [endpoint()]
    if s.mode == "client" and not connect:
        connect = [endpoint()]
    c = zenoh.Config()
    put = lambda path, value: c.insert_json5(path, json.dumps(value))  # noqa: E731
    put("mode", s.mode)
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", s.mode != "client")
    put("scouting/delay", 0)
    put("transport/shared_memory/enabled", False)  # Rule 3
    put("listen/endpoints", listen)
    put("connect/endpoints", connect)
    if s.mode != "router":
        put("connect/timeout_ms", s.connect_timeout_ms)
        put("connect/exit_on_failure", True)
        put("connect/retry", {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 1.5})
    else:
        put("transport/unicast/accept_pending", 1000)
        put("transport/unicast/max_sessions", 4000)
    if s.lease_ms is not None:
        lease = int(s.lease_ms)
        if lease < 100:
            raise ValueError(f"link lease {lease} ms is too short (>= 100 ms)")
        put("transport/link/tx/lease", lease)
    if s.tls is not None or (any(proto_of(ep) == "tls" for ep in listen + connect)
                             and "transport/link/tls" not in s.extra):
        for path, value in tls_config(s.tls, listen + connect).items():
            put(path, value)
    if s.access_control is not None:
        put("access_control", s.access_control)
    for path, value in s.extra.items():
        put(path, value)
    return c


# --- TLS (mutual) and access control (Rule 3) -------------------------------------------------


@dataclass(frozen=True)
class TLSSettings:
    """Mutual TLS for one node: the swarm's CA and this node's certificate and key (PEM files).

    The same certificate serves both sides of a link (a router listens with it, a client
    connects with it), so the world can also join another router."""

    ca: str
    """The swarm CA's certificate: peers must show a certificate it signed."""
    cert: str
    key: str
    close_on_expiry: bool = True
    """Close a link when the peer's certificate expires (Zenoh checks expiry at the handshake
    anyway; this also ends links that outlive it)."""

    @classmethod
    def from_dir(cls, directory: str | os.PathLike, name: str) -> TLSSettings:
        """``<dir>/ca.pem``, ``<dir>/<name>.pem`` and ``<dir>/<name>.key`` (what `dsa certs`
        writes), checked now: SettingsError if one is missing or the key is readable by
        anyone but its owner (chmod 600, as ssh insists)."""
        d = Path(directory)
        paths = {"ca": d / "ca.pem", "cert": d / f"{name}.pem", "key": d / f"{name}.key"}
        for what, path in paths.items():
            if not path.is_file():
                hint = "dsa certs init DIR" if what == "ca" else f"dsa certs issue {d} ..."
                raise SettingsError(f"--tls {d}: no {path.name} (create it with `{hint}`)")
        mode = stat.S_IMODE(paths["key"].stat().st_mode)
        if mode & 0o077:
            raise SettingsError(f"--tls {d}: {paths['key'].name} is readable by others (mode {mode:04o}): "
                                f"chmod 600 {paths['key']}")
        return cls(str(paths["ca"].resolve()), str(paths["cert"].resolve()), str(paths["key"].resolve()))


def proto_of(ep: str) -> str:
    """``tls/10.0.0.1:7447`` -> ``tls``."""
    return ep.partition("/")[0]


def tls_config(tls: TLSSettings | None, endpoints: Sequence[str]) -> dict[str, object]:
    """The config entries for ``tls``; ValueError if an endpoint and the settings disagree."""
    if tls is None:
        raise ValueError(f"endpoint {next(ep for ep in endpoints if proto_of(ep) == 'tls')} needs TLS "
                         "settings (--tls DIR)")
    plain = [ep for ep in endpoints if proto_of(ep) != "tls"]
    if plain:
        raise ValueError(f"endpoint {plain[0]} is not TLS: with --tls use tls/HOST:PORT")
    return {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": {
            "root_ca_certificate": tls.ca, "enable_mtls": True, "verify_name_on_connect": True,
            "listen_certificate": tls.cert, "listen_private_key": tls.key,
            "connect_certificate": tls.cert, "connect_private_key": tls.key,
            "close_link_on_expiration": bool(tls.close_on_expiry),
        },
    }


def is_loopback(ep: str) -> bool:
    """Does endpoint ``ep`` (``tcp/127.0.0.1:7447``) only reach this machine?"""
    host = ep.partition("/")[2].partition("#")[0].partition("?")[0].rpartition(":")[0].strip("[]")
    return host == "localhost" or host.startswith("127.") or host == "::1"


def open_beyond_loopback(listen: Sequence[str]) -> list[str]:
    """The endpoints of ``listen`` that other machines can reach without TLS."""
    return [ep for ep in listen if proto_of(ep) != "tls" and not is_loopback(ep)]


class LogTap:
    """Zenoh's own log, captured: zenoh-python writes it to file descriptor 1, where our
    results go, so the tap moves fd 1 to a pipe, points ``sys.stdout`` at the real stdout
    and hands each log line to its subscribers (deploy/shells/world_security.py reads the access-control
    decisions from it). Once per process: Zenoh's log filter is fixed when it starts.

    The pipe's write end is non-blocking (and 1 MiB deep): Zenoh never waits for this
    process to read its log; a line that does not fit is lost, never the run."""

    _lock = threading.Lock()
    _instance: LogTap | None = None

    BATCH_S = 0.05
    """The tap reads at most once per this many seconds [s], so a busy log costs a few
    wake-ups a second of this process, not one per line (measured: reading line by line
    cost the world half again its CPU at 10 robots)."""

    def __init__(self, directives: str, skip: bytes = b"") -> None:
        self.directives = directives
        self.skip = skip
        """Lines containing these bytes are dropped unread (the bulk that nobody needs)."""
        self._subs: list[Callable[[str], None]] = []
        sys.stdout.flush()
        saved = os.dup(1)
        r, w = os.pipe()
        with contextlib.suppress(OSError, ImportError):
            import fcntl

            fcntl.fcntl(w, getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)  # Linux: a 1 MiB pipe
        os.set_blocking(w, False)
        os.dup2(w, 1)
        os.close(w)
        tty = os.isatty(saved)
        sys.stdout = open(saved, "w", buffering=1 if tty else -1, encoding=sys.stdout.encoding,  # noqa: SIM115
                          errors=sys.stdout.errors, closefd=True)
        user = os.environ.get("RUST_LOG", "").strip()
        os.environ["RUST_LOG"] = ",".join(x for x in (user or "warn", directives) if x)
        zenoh.init_log_from_env_or("warn")
        threading.Thread(target=self._pump, args=(r,), name="zenoh-log", daemon=True).start()

    @classmethod
    def get(cls, directives: str, skip: bytes = b"") -> LogTap:
        """The process's tap, started with ``directives`` (RUST_LOG syntax, added to the
        user's RUST_LOG) and ``skip`` the first time."""
        with cls._lock:
            if cls._instance is None:
                cls._instance = cls(directives, skip)
            return cls._instance

    def subscribe(self, fn: Callable[[str], None]) -> Callable[[], None]:
        """Call ``fn(line)`` on the tap's thread for each line; returns the unsubscriber."""
        with self._lock:
            self._subs = [*self._subs, fn]

        def unsubscribe() -> None:
            with self._lock:
                self._subs = [f for f in self._subs if f is not fn]
        return unsubscribe

    def _pump(self, fd: int) -> None:
        buf = b""
        skip = self.skip
        while True:
            try:
                chunk = os.read(fd, 1 << 20)
            except OSError:
                return
            if not chunk:
                return
            *lines, buf = (buf + chunk).split(b"\n")
            if skip:
                lines = [x for x in lines if skip not in x]
            subs = self._subs
            for raw in lines:
                line = raw.decode("utf-8", "replace")
                if subs:
                    for fn in subs:
                        with contextlib.suppress(Exception):  # a bad subscriber must not stop the log
                            fn(line)
                elif " TRACE " not in line and " DEBUG " not in line:
                    print(f"zenoh: {line}", file=sys.stderr, flush=True)
            time.sleep(self.BATCH_S)


def router_settings(listen: Sequence[str] = (), lease_ms: int | None = None) -> SessionSettings:
    return SessionSettings(mode="router", listen=tuple(listen) or (endpoint(),), lease_ms=lease_ms)


def client_settings(connect: Sequence[str] = (), lease_ms: int | None = None,
                    connect_timeout_ms: int = 30_000, tls: TLSSettings | None = None) -> SessionSettings:
    default = endpoint(proto="tls" if tls is not None else "tcp")
    return SessionSettings(mode="client", connect=tuple(connect) or (default,), lease_ms=lease_ms,
                           connect_timeout_ms=connect_timeout_ms, tls=tls)


def open_session(s: SessionSettings) -> zenoh.Session:
    """Open a session; the caller must :func:`close` it. Raises zenoh.ZError if unreachable.

    Sizes zenoh's thread pools first (:func:`use_runtime`; the first session fixes them)."""
    config = build_config(s)
    use_runtime()
    return zenoh.open(config)


def close(session: zenoh.Session | None) -> None:
    """Close a session, ignoring one that is already closed."""
    if session is None:
        return
    with contextlib.suppress(Exception):
        if not session.is_closed():
            session.close()


@contextlib.contextmanager
def opened(s: SessionSettings) -> Iterator[zenoh.Session]:
    """``with opened(settings) as session:`` -- the session is closed on every exit path."""
    session = open_session(s)
    try:
        yield session
    finally:
        close(session)


# Thin re-exports so other packages never import zenoh themselves.
ZError = zenoh.ZError
Session = zenoh.Session
Sample = zenoh.Sample
Publisher = zenoh.Publisher
Subscriber = zenoh.Subscriber
LivelinessToken = zenoh.LivelinessToken
SampleKind = zenoh.SampleKind
Locality = zenoh.Locality
CongestionControl = zenoh.CongestionControl
Priority = zenoh.Priority
Reliability = zenoh.Reliability
QueryTarget = zenoh.QueryTarget
ConsolidationMode = zenoh.ConsolidationMode


def fifo(capacity: int = 1024) -> zenoh.handlers.FifoChannel:
    """A FIFO channel handler (no Python thread; a full channel blocks the sender)."""
    return zenoh.handlers.FifoChannel(capacity)


def ring(capacity: int = 1024) -> zenoh.handlers.RingChannel:
    """A ring channel handler (no Python thread; a full ring drops the oldest)."""
    return zenoh.handlers.RingChannel(capacity)


def direct_callback(fn, drop=None) -> zenoh.handlers.Callback:
    """A callback run on Zenoh's own receive thread (``indirect=False``): no Python thread is
    started per subscriber. ``fn`` must be short and must not block: hand the sample on with
    ``queue.put_nowait`` or ``loop.call_soon_threadsafe``. The session must be closed."""
    return zenoh.handlers.Callback(fn, drop, indirect=False)


def link_events(session: zenoh.Session, fn: Callable[[bool, str, str | None, str], None]):
    """Call ``fn(opened, remote zid, certificate common name or None, remote locator)`` on
    Zenoh's thread for every link of ``session`` (the current ones first). Keep the returned
    listener as long as you want the events; closing the session ends them."""

    def on_event(ev: zenoh.LinkEvent) -> None:
        link = ev.link
        fn(ev.kind == zenoh.SampleKind.PUT, str(link.zid), link.auth_identifier, str(link.dst))

    return session.info.declare_link_events_listener(direct_callback(on_event), history=True)


def payload_bytes(sample: zenoh.Sample) -> bytes:
    return sample.payload.to_bytes()


def key_of(sample: zenoh.Sample) -> str:
    return str(sample.key_expr)


def is_put(sample: zenoh.Sample) -> bool:
    return sample.kind == zenoh.SampleKind.PUT
