"""Who may do what on the router: Zenoh 1.x access control derived from the keys. Sans-IO.

Rule 1: every permission below is built from the key functions of protocol/keys.py (and the
radio keys of protocol/dots_radio.py), never from string literals, so the access control cannot
drift from the keys. The default is deny: what is not granted here is dropped by the router.

Rule 2: identities are certificate common names, proven by mutual TLS (the router checks
every client's certificate against the swarm's CA): ``world`` for the world, ``robot-<id>``
for robot <id>. A robot certificate re-issued after a revocation gets a new name,
``robot-<id>.<generation>``, because the router tells certificates apart by common name
only (Zenoh 1.10 has no revocation list): leaving a name out of the rules is how a
certificate is revoked (docs/multihost.md, "What holds").

Rule 3: Zenoh filters each message twice on the router: on ingress (from the node that sent
it) and on egress (to each node it is routed to). Both are granted explicitly. The grants,
``<s>`` the swarm::

    robot N  sends      put cmd/N, radio/*/N; query config; liveliness token alive/N;
                        liveliness query alive/N (is another agent already robot N?)
             declares   subscriber tick/N, control, refused/N, radio/N/*; liveliness subscriber world
             receives   put tick/N, control, refused/N, radio/N/*; reply config; liveliness
                        tokens world and alive/N (the answer to its liveliness query);
                        subscriber declarations under dsa/<s>/** (metadata only: it is how a
                        client's publisher learns that the world listens)
    world    sends      put tick/*, control, refused/*; reply config; liveliness token world
             declares   subscriber dsa/<s>/**; queryable config; liveliness subscribers
                        alive/*, host/*/*
             receives   put cmd/*; query config; liveliness tokens alive/*; subscriber
                        declarations under dsa/<s>/**
    anyone   nothing    (no certificate, another CA, an expired certificate: no link at all;
    else                a valid certificate with a name not listed: a link, every message dropped)

Batching hosts (``host/``, ``htick/``, ``hcmd/``) are deliberately absent: one process's
certificate would receive the frames of all its robots, so `--batch` is refused with TLS.
The world's own session is the router itself when it hosts it: Zenoh does not filter a
router's local traffic, so the world's grants matter only when it joins another router.

Rule 4: Zenoh 1.10 reports its decisions only in its log (target
``zenoh::net::routing::interceptor::access_control`` at TRACE, TLS handshake refusals from
``zenoh_link_tls`` at WARN). :class:`LogReader` turns those lines into events; the world
process feeds it (deploy/shells/world_security.py).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dsa.protocol import dots_radio as dots
from dsa.protocol import keys

WORLD = "world"
"""Common name (and file stem) of the world's certificate."""

ROBOT_PREFIX = "robot-"

INGRESS, EGRESS = "ingress", "egress"

PUT, QUERY, REPLY = "put", "query", "reply"
SUBSCRIBER, QUERYABLE = "declare_subscriber", "declare_queryable"
TOKEN, LIVELINESS_SUBSCRIBER = "liveliness_token", "declare_liveliness_subscriber"
LIVELINESS_QUERY = "liveliness_query"

_CN_RE = re.compile(r"robot-(0|[1-9][0-9]{0,4})(?:\.([2-9]|[1-9][0-9]+))?")


def robot_name(robot_id: int) -> str:
    """File stem of robot ``robot_id``'s certificate and key (``robot-<id>.pem``)."""
    return f"{ROBOT_PREFIX}{keys.check_id(robot_id)}"


def robot_cn(robot_id: int, generation: int = 1) -> str:
    """Common name of robot ``robot_id``'s certificate: ``robot-<id>``, then ``robot-<id>.<g>``
    for the g-th certificate issued after revocations (Rule 2)."""
    if isinstance(generation, bool) or not isinstance(generation, int) or generation < 1:
        raise ValueError(f"certificate generation {generation!r} must be an integer >= 1")
    base = robot_name(robot_id)
    return base if generation == 1 else f"{base}.{generation}"


def parse_robot_cn(cn: str) -> tuple[int, int] | None:
    """``robot-3`` -> (3, 1), ``robot-3.2`` -> (3, 2); anything else -> None."""
    m = _CN_RE.fullmatch(cn) if isinstance(cn, str) else None
    if m is None or int(m.group(1)) > keys.MAX_ID:
        return None
    return int(m.group(1)), int(m.group(2) or 1)


# --- identities -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Identities:
    """The certificates of one swarm that the router should know: whose name is whose.

    Written by `dsa certs` (deploy/certs.py) as ``swarm.json`` beside the certificates, read
    by the world to build its access control and to name who connected."""

    swarm: str
    robots: Mapping[int, str] = field(default_factory=dict)
    """Robot id -> common name of its valid certificate."""
    world: tuple[str, ...] = (WORLD,)
    revoked: Mapping[str, int] = field(default_factory=dict)
    """Common name of a revoked certificate -> its robot id (-1: a world certificate)."""

    def __post_init__(self) -> None:
        keys.check_swarm(self.swarm)
        for rid, cn in self.robots.items():
            if (parsed := parse_robot_cn(cn)) is None or parsed[0] != rid:
                raise ValueError(f"robot {rid}'s common name {cn!r} is not robot-{rid}[.<generation>]")
        live = set(self.robots.values()) | set(self.world)
        if live & set(self.revoked):
            raise ValueError(f"common names both valid and revoked: {sorted(live & set(self.revoked))}")

    def who(self, cn: str | None) -> str:
        """A name for the report: ``robot 3``, ``world``, ``revoked robot 3``, ``unknown``..."""
        if cn is None:
            return "no certificate name"
        if cn in self.world:
            return "world"
        if cn in self.revoked:
            rid = self.revoked[cn]
            return "revoked world certificate" if rid < 0 else f"revoked robot {rid}"
        for rid, name in self.robots.items():
            if name == cn:
                return f"robot {rid}"
        return "unknown"

    def to_dict(self) -> dict[str, Any]:
        return {"swarm": self.swarm, "world": list(self.world),
                "robots": {str(k): v for k, v in sorted(self.robots.items())},
                "revoked": dict(sorted(self.revoked.items()))}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Identities:
        try:
            return cls(swarm=d["swarm"], world=tuple(d.get("world", (WORLD,))),
                       robots={int(k): str(v) for k, v in d.get("robots", {}).items()},
                       revoked={str(k): int(v) for k, v in d.get("revoked", {}).items()})
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"not a swarm identity file: {exc}") from None


# --- the grants (Rule 3) ----------------------------------------------------------------------


@dataclass(frozen=True)
class Grant:
    """Messages of some kinds on some keys, in one direction through the router."""

    flow: str
    messages: tuple[str, ...]
    keys: tuple[str, ...]


def robot_grants(swarm: str, robot_id: int) -> tuple[Grant, ...]:
    """What robot ``robot_id``'s certificate may do (Rule 3)."""
    s, n = swarm, robot_id
    return (
        Grant(INGRESS, (PUT,), (keys.cmd(s, n), dots.radio_outbox(s, n))),
        Grant(INGRESS, (SUBSCRIBER,), (keys.tick(s, n), keys.control(s), keys.refused(s, n),
                                       dots.radio_inbox(s, n))),
        Grant(INGRESS, (QUERY,), (keys.config(s),)),
        Grant(INGRESS, (TOKEN, LIVELINESS_QUERY), (keys.alive(s, n),)),
        Grant(INGRESS, (LIVELINESS_SUBSCRIBER,), (keys.world_alive(s),)),
        Grant(EGRESS, (PUT,), (keys.tick(s, n), keys.control(s), keys.refused(s, n), dots.radio_inbox(s, n))),
        Grant(EGRESS, (REPLY,), (keys.config(s),)),
        Grant(EGRESS, (TOKEN,), (keys.world_alive(s), keys.alive(s, n))),
        Grant(EGRESS, (SUBSCRIBER,), (keys.all_keys(s),)),
    )


def world_grants(swarm: str) -> tuple[Grant, ...]:
    """What the world's certificate may do when it joins another router (Rule 3)."""
    s = swarm
    return (
        Grant(INGRESS, (PUT,), (keys.tick_all(s), keys.control(s), keys.refused_all(s))),
        Grant(INGRESS, (SUBSCRIBER,), (keys.all_keys(s),)),
        Grant(INGRESS, (QUERYABLE,), (keys.config(s),)),
        Grant(INGRESS, (REPLY,), (keys.config(s),)),
        Grant(INGRESS, (TOKEN,), (keys.world_alive(s),)),
        Grant(INGRESS, (LIVELINESS_SUBSCRIBER,), (keys.alive_all(s), keys.host_alive_all(s))),
        Grant(EGRESS, (PUT,), (keys.cmd_all(s),)),
        Grant(EGRESS, (QUERY,), (keys.config(s),)),
        Grant(EGRESS, (TOKEN,), (keys.alive_all(s),)),
        Grant(EGRESS, (SUBSCRIBER,), (keys.all_keys(s),)),
    )


def access_control(ids: Identities) -> dict[str, Any]:
    """The Zenoh 1.x ``access_control`` config for ``ids``: one subject per identity (its
    valid common names), its grants as allow rules, default deny. Revoked names are in no
    subject, so they match none and get the default."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def add(subject: str, cns: Iterable[str], grants: Iterable[Grant]) -> None:
        ids_ = []
        for k, g in enumerate(grants):
            rid = f"{subject}/{k}"
            rules.append({"id": rid, "permission": "allow", "flows": [g.flow],
                          "messages": list(g.messages), "key_exprs": list(g.keys)})
            ids_.append(rid)
        subjects.append({"id": subject, "cert_common_names": list(cns)})
        policies.append({"id": subject, "rules": ids_, "subjects": [subject]})

    if ids.world:
        add(WORLD, ids.world, world_grants(ids.swarm))
    for rid, cn in sorted(ids.robots.items()):
        add(robot_name(rid), (cn,), robot_grants(ids.swarm, rid))
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --- reading Zenoh's decisions from its log (Rule 4) ------------------------------------------


@dataclass(frozen=True)
class Denied:
    """The router dropped one message (or declaration) from or to node ``zid``."""

    zid: str
    action: str
    """As Zenoh names it: Put, Query, Declare Subscriber, ..."""
    flow: str
    key: str
    cn: str | None = None
    """The certificate's common name, when the log line names it."""


@dataclass(frozen=True)
class NoSubject:
    """Node ``zid`` connected with credentials that match no identity: everything it sends is
    dropped (a revoked or unknown certificate name)."""

    zid: str


@dataclass(frozen=True)
class TlsRefused:
    """The router refused a TLS handshake (Zenoh does not log the peer's address)."""

    reason: str
    detail: str


@dataclass(frozen=True)
class LogLine:
    """Any other log line, for stderr."""

    level: str
    target: str
    text: str


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LINE = re.compile(r"^\S+\s+(?P<level>TRACE|DEBUG|INFO|WARN|ERROR)\s+(?:\S+\s+)?ThreadId\((?P<tid>\d+)\)\s+"
                   r"(?P<target>[\w:]+): (?P<msg>.*)$")
_DECISION = re.compile(r"^(?:(?P<cached>Using cached result: )(?P<zid_c>[0-9a-f]+)|(?P<zid>[0-9a-f]+) on (?P<subject>\S+))"
                       r" is (?P<verdict>authorized|unauthorized) to (?P<action>.+?) \((?P<flow>ingress|egress)\) on "
                       r"(?P<key>\S+)$")
_CACHING = re.compile(r"^ACL \((?P<flow>ingress|egress)\): caching permissions for `(?P<key>[^`]*)`")
_CN_IN_SUBJECT = re.compile(r"CertCommonName\(([^)]*)\)")
_UNMATCHED = re.compile(r"^(?P<zid>[0-9a-f]+) did not match any configured ACL subject")
ACL_TARGET = "zenoh::net::routing::interceptor::access_control"
TLS_TARGET = "zenoh_link_tls"

TLS_REASONS = (
    ("peer sent no certificates", "no client certificate"),
    ("expired", "certificate expired"),
    ("notvalidyet", "certificate not yet valid"),
    ("not valid yet", "certificate not yet valid"),
    ("unknownissuer", "certificate not issued by the swarm CA"),
    ("badsignature", "certificate not issued by the swarm CA"),
    ("alert: unknownca", "client does not trust the world's certificate (another CA)"),
    ("revoked", "certificate revoked"),
    ("corrupt message", "not a TLS client (plain TCP?)"),
    ("timeout during tls handshake", "handshake not finished in time (a client too slow, or gone)"),
    ("tls handshake eof", "client left during the handshake"),
    ("connection reset", "client left during the handshake"),
    ("broken pipe", "client left during the handshake"),
)
"""(substring of Zenoh's message, lower case) -> the reason the report gives."""

LOG_DIRECTIVES = f"{ACL_TARGET}=trace,{TLS_TARGET}=warn"
"""The Zenoh log filter (RUST_LOG syntax) that makes Zenoh write what :class:`LogReader` needs."""
TLS_LOG_DIRECTIVES = f"{TLS_TARGET}=warn"
"""Only the TLS handshake refusals (a few lines; Zenoh's access-control decisions come at
TRACE with a line for every message, allowed or not, which costs the router CPU)."""
CLIENT_LOG_DIRECTIVES = "zenoh::net::runtime::orchestrator=debug"
"""What a client needs to say why it cannot connect (Zenoh logs the TLS error at DEBUG)."""
_CONNECT_ERROR = re.compile(r"Unable to connect to configured peer (?P<ep>\S+?)! (?:.*?: )?(?P<why>invalid peer "
                            r"certificate: .*|received fatal alert: .*|peer sent no certificates.*)$")


def connect_error(line: str) -> tuple[str, str] | None:
    """(endpoint, TLS error) from a client's log line, when it could not connect for a TLS
    reason (the world's certificate has another name, another CA, expired; or ours was
    refused), else None."""
    m = _LINE.match(_ANSI.sub("", line).rstrip())
    if m is None:
        return None
    c = _CONNECT_ERROR.search(m.group("msg"))
    if c is None:
        return None
    why = c.group("why").split(". Hint:")[0].split(" at /")[0].split(".. Retry")[0].rstrip(".")
    return c.group("ep"), why


LOG_NOISE = b" is authorized to "
"""In every line Zenoh writes for a message it lets through: the bulk of the log, and of no
use to :class:`LogReader` (a link's certificate name also comes with its link event)."""


class LogReader:
    """Zenoh's log lines in, events out: :class:`Denied`, :class:`NoSubject`,
    :class:`TlsRefused`, :class:`LogLine` (anything else worth showing) or None.

    When Zenoh first meets a key on a link it evaluates every kind of message for it at once
    and logs each verdict after an ``ACL (<flow>): caching permissions for `<key>``` line;
    those are evaluations, not messages, and only teach us the link's certificate name.
    A message is a ``Using cached result`` line, or a verdict outside such an evaluation."""

    def __init__(self) -> None:
        self._evaluating: dict[str, tuple[str, str]] = {}
        """Thread id -> (flow, key) of the cache evaluation it is logging."""
        self.cn_of: dict[str, str] = {}
        """Node id -> certificate common name, as learnt from the log."""

    def feed(self, raw: str) -> Denied | NoSubject | TlsRefused | LogLine | None:
        line = _ANSI.sub("", raw).rstrip()
        m = _LINE.match(line)
        if m is None:
            return LogLine("", "", line) if line.strip() else None
        level, tid, target, msg = m.group("level", "tid", "target", "msg")
        if target == ACL_TARGET:
            return self._acl(tid, msg)
        self._evaluating.pop(tid, None)
        if target.startswith(TLS_TARGET) and level in ("WARN", "ERROR"):
            return _tls(msg)
        if level in ("WARN", "ERROR"):
            return LogLine(level, target, msg)
        return None

    def _acl(self, tid: str, msg: str) -> Denied | NoSubject | None:
        c = _CACHING.match(msg)
        if c is not None:
            self._evaluating[tid] = (c.group("flow"), c.group("key"))
            return None
        d = _DECISION.match(msg)
        if d is None:
            self._evaluating.pop(tid, None)
            u = _UNMATCHED.match(msg)
            return NoSubject(u.group("zid")) if u is not None else None
        zid = d.group("zid") or d.group("zid_c")
        if d.group("subject"):
            cn = _CN_IN_SUBJECT.search(d.group("subject"))
            if cn is not None:
                self.cn_of[zid] = cn.group(1)
        flow, key = d.group("flow"), d.group("key")
        if d.group("cached") is None and self._evaluating.get(tid) == (flow, key):
            return None  # a cache evaluation, not a message
        self._evaluating.pop(tid, None)
        if d.group("verdict") == "authorized":
            return None
        return Denied(zid, d.group("action"), flow, key, self.cn_of.get(zid))


def _tls(msg: str) -> TlsRefused:
    detail = msg.split(". Hint:", 1)[0].strip()
    low = detail.lower().replace("_", "")
    for needle, reason in TLS_REASONS:
        if needle.replace("_", "") in low:
            return TlsRefused(reason, detail)
    return TlsRefused("other TLS error", detail)
