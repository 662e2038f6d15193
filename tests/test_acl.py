"""protocol/acl.py: the access control derived from the keys, and Zenoh's decisions read back.

The grants are checked against a model of Zenoh 1.10's decision (authorization.rs: for the
subject whose common name matches, a deny rule including the key wins, then an allow rule
including it, else the default, deny), with Zenoh's own key-expression inclusion. That the
real router decides the same is tested over TLS in tests/test_zenoh_tls.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from dsa.protocol import acl, keys
from dsa.protocol import dots_radio as dots
from dsa.shells import session as zs

FIXTURE = Path(__file__).parent / "fixtures" / "zenoh_acl_log.txt"
S = "lab"
N_ROBOTS = 4
IDS = acl.Identities(S, robots={i: acl.robot_cn(i) for i in range(N_ROBOTS)}, revoked={"robot-9": 9})
CONFIG = acl.access_control(IDS)


def permits(config: dict, cn: str | None, message: str, flow: str, key: str) -> bool:
    """Zenoh 1.10's decision for a node with certificate ``cn`` (authorization.rs)."""
    subjects = {s["id"] for s in config["subjects"] if cn is not None and cn in s.get("cert_common_names", ())}
    rules = {r["id"]: r for r in config["rules"]}
    mine = [rules[r] for p in config["policies"] if set(p["subjects"]) & subjects for r in p["rules"]]

    def matching(permission: str) -> bool:
        return any(r["permission"] == permission and flow in r["flows"] and message in r["messages"]
                   and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]) for r in mine)

    if matching("deny"):
        return False
    return matching("allow") or config["default_permission"] == "allow"


def robot_keys(s: str, n: int) -> list[str]:
    """Every per-robot key robot ``n``'s node could touch."""
    return [keys.tick(s, n), keys.cmd(s, n), keys.alive(s, n), keys.refused(s, n), keys.host_tick(s, n),
            keys.host_cmd(s, n),
            keys.host_alive(s, n, n + 1), *(dots.radio_key(s, n, m) for m in range(N_ROBOTS) if m != n)]


SHARED = [keys.control(S), keys.config(S), keys.world_alive(S), keys.all_keys(S), keys.tick_all(S), keys.cmd_all(S),
          keys.alive_all(S), keys.refused_all(S)]
UNIVERSE = [k for m in range(N_ROBOTS) for k in robot_keys(S, m)] + SHARED


def robot_may(n: int, message: str, flow: str, key: str) -> bool:
    """The issue's rule, written from the key layout (not from protocol/acl.py): robot n
    publishes only its command and its own radio packets, subscribes only to its ticks, the
    control key, the world's refusal addressed to it and the radio addressed to it, joins as
    itself (after asking whether another agent already holds its token) and fetches the config."""
    radio = None
    if "/radio/" in key:
        radio = dots.parse_radio_key(S, key)
    own = {
        (acl.PUT, acl.INGRESS): key == keys.cmd(S, n) or (radio is not None and radio[1] == n),
        (acl.SUBSCRIBER, acl.INGRESS): key in (keys.tick(S, n), keys.control(S), keys.refused(S, n))
        or (radio is not None and radio[0] == n),
        (acl.QUERY, acl.INGRESS): key == keys.config(S),
        (acl.TOKEN, acl.INGRESS): key == keys.alive(S, n),
        (acl.LIVELINESS_QUERY, acl.INGRESS): key == keys.alive(S, n),
        (acl.LIVELINESS_SUBSCRIBER, acl.INGRESS): key == keys.world_alive(S),
        (acl.PUT, acl.EGRESS): key in (keys.tick(S, n), keys.control(S), keys.refused(S, n))
        or (radio is not None and radio[0] == n),
        (acl.REPLY, acl.EGRESS): key == keys.config(S),
        (acl.TOKEN, acl.EGRESS): key in (keys.world_alive(S), keys.alive(S, n)),
    }
    return own.get((message, flow), False)


MESSAGES = ("put", "delete", "query", "reply", "declare_subscriber", "declare_queryable", "liveliness_token",
            "liveliness_query", "declare_liveliness_subscriber")


@pytest.mark.parametrize("n", range(N_ROBOTS))
def test_robot_may_use_its_own_keys_and_nothing_else(n):
    cn = acl.robot_cn(n)
    n_allowed = 0
    for message in MESSAGES:
        for flow in (acl.INGRESS, acl.EGRESS):
            if (message, flow) == (acl.SUBSCRIBER, acl.EGRESS):
                continue  # declarations routed to the robot: below
            for key in UNIVERSE:
                want = robot_may(n, message, flow, key)
                assert permits(CONFIG, cn, message, flow, key) == want, (cn, message, flow, key)
                n_allowed += want
    radio = N_ROBOTS - 1  # packets to or from each other robot
    # put cmd + radio out; subscribe tick, control, refused, radio in; query; token; liveliness
    # query of its own token; world's token subscription; receive tick, control, refused, radio
    # in; the config reply; the world's token and its own (the liveliness query's answer)
    assert n_allowed == (1 + radio) + (3 + radio) + 1 + 1 + 1 + 1 + (3 + radio) + 1 + 2


def test_a_robot_cannot_reach_another_swarm():
    for message in MESSAGES:
        for flow in (acl.INGRESS, acl.EGRESS):
            for key in [*robot_keys("other", 1), keys.control("other"), keys.all_keys("other")]:
                assert not permits(CONFIG, acl.robot_cn(1), message, flow, key)


def test_subscriber_declarations_routed_to_a_robot_stay_in_its_swarm():
    """The one swarm-wide grant: Zenoh routes the world's subscriber (dsa/<s>/**) to a
    client so that its publisher on cmd/N knows someone listens; without it only the first
    command of a run gets through (measured)."""
    assert permits(CONFIG, "robot-1", acl.SUBSCRIBER, acl.EGRESS, keys.all_keys(S))
    assert not permits(CONFIG, "robot-1", acl.SUBSCRIBER, acl.EGRESS, keys.all_keys("other"))
    assert not permits(CONFIG, "robot-1", acl.SUBSCRIBER, acl.EGRESS, "**")


@pytest.mark.parametrize("cn", [None, "robot-9", "robot-4", "robot-1.2", "world.2", "intruder", ""])
def test_no_certificate_name_outside_the_identities_may_do_anything(cn):
    for message in MESSAGES:
        for flow in (acl.INGRESS, acl.EGRESS):
            for key in UNIVERSE:
                assert not permits(CONFIG, cn, message, flow, key), (cn, message, flow, key)


def test_world_publishes_ticks_and_control_and_hears_commands():
    w = acl.WORLD
    for n in range(N_ROBOTS):
        assert permits(CONFIG, w, acl.PUT, acl.INGRESS, keys.tick(S, n))
        assert permits(CONFIG, w, acl.PUT, acl.EGRESS, keys.cmd(S, n))
        assert not permits(CONFIG, w, acl.PUT, acl.INGRESS, keys.cmd(S, n))
        assert not permits(CONFIG, w, acl.TOKEN, acl.INGRESS, keys.alive(S, n))
    assert permits(CONFIG, w, acl.PUT, acl.INGRESS, keys.control(S))
    assert permits(CONFIG, w, acl.PUT, acl.INGRESS, keys.refused(S, 2))
    assert permits(CONFIG, w, acl.QUERYABLE, acl.INGRESS, keys.config(S))
    assert permits(CONFIG, w, acl.REPLY, acl.INGRESS, keys.config(S))
    assert permits(CONFIG, w, acl.TOKEN, acl.INGRESS, keys.world_alive(S))
    assert not permits(CONFIG, w, acl.PUT, acl.INGRESS, keys.host_tick(S, 0))


def test_nothing_but_the_world_publishes_ticks_or_control():
    names = [acl.WORLD, *IDS.robots.values(), *IDS.revoked, "x"]
    for cn in names:
        for key in (keys.tick(S, 0), keys.tick(S, 3), keys.control(S)):
            assert permits(CONFIG, cn, acl.PUT, acl.INGRESS, key) == (cn == acl.WORLD)


def test_grants_follow_the_key_functions(monkeypatch):
    """The rules are computed from protocol/keys.py: change a key's layout and they follow."""
    monkeypatch.setattr(keys, "cmd", lambda swarm, rid: f"{keys.prefix(swarm)}/command/{rid}")
    cfg = acl.access_control(IDS)
    assert permits(cfg, "robot-2", acl.PUT, acl.INGRESS, f"dsa/{S}/command/2")
    assert not permits(cfg, "robot-2", acl.PUT, acl.INGRESS, f"dsa/{S}/cmd/2")
    every = {k for r in CONFIG["rules"] for k in r["key_exprs"]}
    assert all(k.startswith(keys.prefix(S) + "/") for k in every)


def test_revoked_names_are_in_no_subject_and_a_reissue_has_its_own():
    ids = acl.Identities(S, robots={3: acl.robot_cn(3, 2)}, revoked={acl.robot_cn(3): 3})
    cfg = acl.access_control(ids)
    assert permits(cfg, "robot-3.2", acl.PUT, acl.INGRESS, keys.cmd(S, 3))
    assert not permits(cfg, "robot-3", acl.PUT, acl.INGRESS, keys.cmd(S, 3))
    assert ids.who("robot-3") == "revoked robot 3" and ids.who("robot-3.2") == "robot 3"
    with pytest.raises(ValueError):
        acl.Identities(S, robots={3: "robot-3"}, revoked={"robot-3": 3})
    with pytest.raises(ValueError):
        acl.Identities(S, robots={3: "robot-4"})


def test_common_names():
    assert acl.robot_cn(7) == "robot-7" and acl.robot_cn(7, 3) == "robot-7.3"
    assert acl.parse_robot_cn("robot-7.3") == (7, 3) and acl.parse_robot_cn("robot-0") == (0, 1)
    for bad in ("robot-07", "robot-7.1", "robot-7.", "robot-", "world", "robot-70000", None):
        assert acl.parse_robot_cn(bad) is None, bad
    with pytest.raises(ValueError):
        acl.robot_cn(1, 0)
    assert acl.Identities.from_dict(IDS.to_dict()) == IDS
    with pytest.raises(ValueError):
        acl.Identities.from_dict({"robots": {}})


def test_zenoh_accepts_the_config():
    """A router with this access control opens (Zenoh refuses to start on a malformed one)."""
    bad = {**CONFIG, "policies": [*CONFIG["policies"], {"id": "x", "rules": ["nope"], "subjects": ["robot-0"]}]}
    with pytest.raises(zs.ZError):
        zs.open_session(zs.SessionSettings(mode="router", listen=(zs.endpoint(port=0),), access_control=bad))
    with zs.opened(zs.SessionSettings(mode="router", listen=(zs.endpoint(port=0),), access_control=CONFIG)) as s:
        assert not s.is_closed()


# --- Zenoh's log, read back ------------------------------------------------------------------


def _events():
    r = acl.LogReader()
    return [ev for ev in (r.feed(line) for line in FIXTURE.read_text(encoding="utf-8").splitlines()) if ev], r


def test_log_reader_counts_refused_messages_not_cache_evaluations():
    """The fixture is a real router's log (Zenoh 1.10.2): robot 2's certificate sent 7 rounds of
    forged cmd/3, tick/3 and control, declared a token alive/3 and subscribed to tick/3 and to
    the whole swarm; a revoked robot-3 certificate tried the same; then a client without a
    certificate, an expired certificate and plain TCP knocked."""
    evs, reader = _events()
    denied = [e for e in evs if isinstance(e, acl.Denied)]
    by = {}
    for e in denied:
        by[(e.cn, e.action, e.key)] = by.get((e.cn, e.action, e.key), 0) + 1
    r2 = "bcace45c6beadd171f8717a09836cc90"
    assert reader.cn_of == {r2: "robot-2"}
    assert by[("robot-2", "Put", keys.cmd("default", 3))] == 7
    assert by[("robot-2", "Put", keys.tick("default", 3))] == 7
    assert by[("robot-2", "Put", keys.control("default"))] == 7
    assert by[("robot-2", "Declare Subscriber", keys.tick("default", 3))] == 1
    assert by[("robot-2", "Declare Subscriber", keys.all_keys("default"))] == 1
    assert by[("robot-2", "Liveliness Token", keys.alive("default", 3))] == 1
    # the revoked certificate matches no subject: its lines carry no name (the world adds it
    # from the link), and its publishers stop after one message: nobody is declared to them
    anon = {k: v for k, v in by.items() if k[0] is None}
    assert anon == {(None, "Put", keys.cmd("default", 3)): 1, (None, "Put", keys.tick("default", 3)): 1,
                    (None, "Put", keys.control("default")): 1, (None, "Liveliness Token", keys.alive("default", 3)): 1,
                    (None, "Declare Subscriber", keys.tick("default", 3)): 1}
    assert all(e.flow == acl.INGRESS for e in denied)
    assert [e.zid for e in evs if isinstance(e, acl.NoSubject)] == ["372e1a7cd6fdc4504792e87c23a2e838"]
    reasons = [e.reason for e in evs if isinstance(e, acl.TlsRefused)]
    assert reasons.count("no client certificate") == 7
    assert reasons.count("certificate expired") == 2
    assert reasons.count("not a TLS client (plain TCP?)") == 2
    assert len(reasons) == 11
    others = [e for e in evs if isinstance(e, acl.LogLine)]
    assert [e.level for e in others] == ["ERROR", "ERROR"]  # Zenoh: "Unknown token id" for the refused tokens


def test_log_reader_ignores_authorized_and_garbage():
    r = acl.LogReader()
    ok = ("2026-12-16T14:08:30.1Z TRACE rx-0 ThreadId(10) zenoh::net::routing::interceptor::access_control: "
          "Using cached result: abc is authorized to Put (ingress) on dsa/s/cmd/2")
    assert r.feed(ok) is None
    assert r.feed("") is None
    assert r.feed("not a log line") == acl.LogLine("", "", "not a log line")
    assert r.feed("2026-12-16T14:08:30.1Z  INFO ThreadId(01) zenoh::net::runtime: Using ZID: abc") is None
    w = r.feed("2026-12-16T14:08:30.1Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: invalid peer "
               "certificate: UnknownIssuer. Hint: increase the system open file limit.")
    assert w == acl.TlsRefused("certificate not issued by the swarm CA", "invalid peer certificate: UnknownIssuer")
    a = r.feed("2026-12-16T14:43:41.9Z  WARN acc-0 ThreadId(06) zenoh_link_tls::unicast: received fatal alert: "
               "UnknownCA. Hint: increase the system open file limit.")
    assert a.reason == "client does not trust the world's certificate (another CA)"


@pytest.mark.parametrize("msg, reason", [
    ("Timeout during TLS handshake", "handshake not finished in time (a client too slow, or gone)"),
    ("tls handshake eof", "client left during the handshake"),
    ("Connection reset by peer (os error 104)", "client left during the handshake"),
    ("Broken pipe (os error 32)", "client left during the handshake"),
    ("something Zenoh has not said before", "other TLS error"),
])
def test_a_handshake_cut_short_is_named_not_other(msg, reason):
    """A client that gives up mid-handshake (an attacker's process ending, under load) is a
    refusal the report names; only what no rule knows is "other"."""
    w = acl.LogReader().feed(f"2026-12-16T14:08:30.1Z  WARN acc-0 ThreadId(05) zenoh_link_tls::unicast: {msg}. "
                             "Hint: increase the system open file limit.")
    assert w == acl.TlsRefused(reason, msg)


def test_a_client_says_why_it_cannot_connect():
    line = ("2026-12-16T14:47:01.2Z DEBUG ThreadId(01) zenoh::net::runtime::orchestrator: Unable to connect to "
            "configured peer tls/127.0.0.1:46891! Can not create a new TLS link bound to IpAddress(V4(Ipv4Addr([127, 0, "
            "0, 1]))): invalid peer certificate: certificate does not allow extended key usage for server "
            "authentication, allows client authentication at /root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/"
            "cc83980/io/zenoh-links/zenoh-link-tls/src/unicast.rs:378.. Retry in 50ms.")
    why = ("invalid peer certificate: certificate does not allow extended key usage for server authentication, "
           "allows client authentication")
    assert acl.connect_error(line) == ("tls/127.0.0.1:46891", why)
    assert acl.connect_error("2026-12-16T14:47:01.2Z DEBUG ThreadId(01) zenoh::net::runtime::orchestrator: "
                             "Try to connect: tls/127.0.0.1:1") is None
