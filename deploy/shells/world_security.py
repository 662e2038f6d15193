"""The world's side of a secure swarm: its TLS settings and access control, and what the
router refused, for the run's report.

Rules:
1. `--tls DIR` (a directory written by `dsa certs`) makes the world's router speak only
   mutual TLS and enforce the access control of protocol/acl.py, built from DIR's
   swarm.json: the identities whose certificates are valid, minus the revoked ones.
2. Every refusal the router makes is in the report's ``security`` section, as faithfully as
   Zenoh 1.10 lets the world see it:
   - each link that opens, with the remote node's id, address and certificate common name
     (Zenoh's link events: ``auth_identifier``);
   - each message or declaration the access control drops, with the key, the kind, the
     direction and the certificate's name (Zenoh logs these decisions, at TRACE, in its own
     log, which the world captures: deploy/shells/session.LogTap, protocol/acl.LogReader);
   - each TLS handshake the router refuses, by reason (no certificate, expired, another CA,
     not TLS at all). Zenoh logs no address for these, so who tried is not known.
   What is not visible: an attempt that never reaches the router (a client that gives up
   before connecting), and which process on a machine used a certificate.
3. Without TLS, a world that listens beyond loopback says so on stderr and in the report.
"""

from __future__ import annotations

import datetime as dt
import json
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dsa.protocol import acl, keys
from dsa.protocol.errors import SettingsError
from dsa.shells import session as zs

INVENTORY = "swarm.json"


@dataclass(frozen=True)
class WorldSecurity:
    """What `--tls DIR` gives the world (Rule 1)."""

    dir: str
    tls: zs.TLSSettings
    identities: acl.Identities
    world_not_after: str | None = None

    @property
    def access_control(self) -> dict[str, Any]:
        return acl.access_control(self.identities)

    @classmethod
    def load(cls, directory: str, swarm: str, now: dt.datetime | None = None) -> WorldSecurity:
        """Read DIR; SettingsError (one line) if it cannot serve ``swarm`` now."""
        d = Path(directory)
        tls = zs.TLSSettings.from_dir(d, acl.WORLD)
        inv = d / INVENTORY
        try:
            raw = json.loads(inv.read_text())
            ids = acl.Identities.from_dict(raw)
        except (OSError, ValueError) as exc:
            raise SettingsError(f"--tls {d}: cannot read {INVENTORY} ({exc}): copy it with the world's "
                                "certificate (`dsa certs bundle DIR OUT --world`)") from None
        if ids.swarm != keys.check_swarm(swarm):
            raise SettingsError(f"--tls {d}: these certificates are for swarm {ids.swarm!r}, not {swarm!r} "
                                "(one CA per swarm: pass --swarm or use that swarm's directory)")
        not_after = raw.get("certs", {}).get(acl.WORLD, {}).get("not_after")
        if not_after is not None:
            now = now or dt.datetime.now(dt.UTC)
            if dt.datetime.fromisoformat(not_after) <= now:
                raise SettingsError(f"--tls {d}: the world's certificate expired on {not_after}: "
                                    f"`dsa certs issue {d} --world`")
        return cls(str(d.resolve()), tls, ids, not_after)


class SecurityMonitor:
    """Collects the router's refusals (Rule 2) and the warnings (Rule 3) of one world.

    Threads: log lines arrive on the log tap's thread, link events on Zenoh's; both only
    update counters under ``_lock``."""

    def __init__(self, security: WorldSecurity | None, listen: Sequence[str], mode: str = "router",
                 acl_log: bool = True) -> None:
        self.security = security
        self.mode = mode
        self.acl_log = acl_log
        """Read the access control's decisions from Zenoh's log (TRACE: a line per message);
        False keeps only the handshake refusals, and the report says messages were not seen."""
        self.warnings: list[str] = []
        if security is None:
            open_ = zs.open_beyond_loopback(listen)
            if open_ and mode == "router":
                self.warnings.append(
                    f"listening on {', '.join(open_)} without TLS: anyone who reaches this port can read "
                    "every robot's frames and send any command; use --tls DIR (docs/multihost.md)")
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._reader = acl.LogReader()
        self._links: list[dict[str, Any]] = []
        self._open: dict[tuple[str, str], dict[str, Any]] = {}
        self._denied: dict[tuple[str, str, str, str], dict[str, Any]] = {}
        self._handshakes: dict[str, int] = {}
        self._handshake_details: dict[str, str] = {}
        self._unmatched: dict[str, dict[str, Any]] = {}
        self._unsubscribe: Callable[[], None] | None = None

    def start(self) -> None:
        """Print the warnings; with TLS, start reading Zenoh's log (before the session opens,
        so the first handshake is seen)."""
        for w in self.warnings:
            print(f"world: warning: {w}", file=sys.stderr, flush=True)
        if self.security is not None:
            directives = acl.LOG_DIRECTIVES if self.acl_log else acl.TLS_LOG_DIRECTIVES
            self._unsubscribe = zs.LogTap.get(directives, acl.LOG_NOISE).subscribe(self._on_line)

    def attach(self, session: zs.Session) -> Any:
        """Follow the session's links; keep the returned listener while the session is open."""
        return zs.link_events(session, self._on_link) if self.security is not None else None

    def stop(self) -> None:
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None

    # --- events ---------------------------------------------------------------------------

    def _now(self) -> float:
        return round(time.monotonic() - self._t0, 3)

    def _who(self, cn: str | None) -> str:
        return self.security.identities.who(cn) if self.security is not None else "-"

    def _on_link(self, opened: bool, zid: str, cn: str | None, remote: str) -> None:
        with self._lock:
            if opened:
                rec: dict[str, Any] = {"zid": zid, "cn": cn, "who": self._who(cn), "remote": remote, "opened_s": self._now(),
                       "closed_s": None}
                self._links.append(rec)
                self._open[(zid, remote)] = rec
            else:
                closed = self._open.pop((zid, remote), None)
                if closed is not None:
                    closed["closed_s"] = self._now()

    def _cn_of(self, zid: str) -> str | None:
        cn = self._reader.cn_of.get(zid)
        if cn is None:
            cn = next((r["cn"] for r in reversed(self._links) if r["zid"] == zid), None)
        return cn

    def _on_line(self, line: str) -> None:
        ev = self._reader.feed(line)
        if ev is None:
            return
        with self._lock:
            if isinstance(ev, acl.Denied):
                k = (ev.zid, ev.action, ev.flow, ev.key)
                rec = self._denied.get(k)
                if rec is None:
                    cn = ev.cn or self._cn_of(ev.zid)
                    rec = self._denied[k] = {"cn": cn, "who": self._who(cn), "zid": ev.zid, "action": ev.action,
                                             "flow": ev.flow, "key": ev.key, "count": 0, "first_s": self._now()}
                rec["count"] += 1
                return
            if isinstance(ev, acl.TlsRefused):
                self._handshakes[ev.reason] = self._handshakes.get(ev.reason, 0) + 1
                self._handshake_details.setdefault(ev.reason, ev.detail)
                return
            if isinstance(ev, acl.NoSubject):
                cn = self._cn_of(ev.zid)
                self._unmatched.setdefault(ev.zid, {"zid": ev.zid, "cn": cn, "who": self._who(cn),
                                                    "at_s": self._now()})
                return
        if "Unknown token id" in ev.text and any(k[1] == "Liveliness Token" for k in self._denied):
            print(f"zenoh: {ev.level} {ev.target}: {ev.text} (the withdrawal of a refused liveliness token)",
                  file=sys.stderr, flush=True)
            return
        if not ev.level:  # not a log line: something else wrote to fd 1
            print(ev.text, file=sys.stderr, flush=True)
            return
        print(f"zenoh: {ev.level} {ev.target}: {ev.text}".rstrip(), file=sys.stderr, flush=True)

    # --- report ---------------------------------------------------------------------------

    def report(self) -> dict[str, Any]:
        """The report's ``security`` section."""
        sec = self.security
        with self._lock:
            links = [dict(r) for r in self._links]
            denied = sorted((dict(r) for r in self._denied.values()), key=lambda r: (str(r["cn"]), r["key"], r["action"]))
            unmatched = []
            for r in self._unmatched.values():  # the name may have come in after the line
                cn = r["cn"] or self._cn_of(r["zid"])
                unmatched.append({**r, "cn": cn, "who": self._who(cn)})
            for r in denied:
                if r["cn"] is None:
                    r["cn"] = self._cn_of(r["zid"])
                    r["who"] = self._who(r["cn"])
            handshakes = dict(sorted(self._handshakes.items()))
            details = dict(sorted(self._handshake_details.items()))
        out: dict[str, Any] = {"tls": sec is not None, "warnings": list(self.warnings)}
        if sec is None:
            out["summary"] = "plain TCP" + (" (open beyond loopback)" if self.warnings else "")
            return out
        n_msgs = sum(r["count"] for r in denied)
        n_hs = sum(handshakes.values())
        seen = f"{n_msgs} messages refused" if self.acl_log else "refused messages not read (--no-acl-log)"
        out.update({
            "mutual_tls": True,
            "access_control": self.mode == "router",
            "certificates": sec.dir,
            "world_certificate_not_after": sec.world_not_after,
            "identities": {"robots": len(sec.identities.robots), "revoked": len(sec.identities.revoked)},
            "links": links,
            "handshakes_refused": handshakes,
            "handshake_errors": details,
            "links_without_identity": unmatched,
            "messages_refused": denied if self.acl_log else None,
            "summary": (f"mutual TLS{' + access control' if self.mode == 'router' else ''}: {len(links)} links "
                        f"({len(unmatched)} without identity), {n_hs} handshakes refused, {seen}"),
        })
        return out
