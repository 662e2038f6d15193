"""deploy/shells/world_security.py: loading --tls DIR, and the report of what the router refused (fed with a
real Zenoh 1.10.2 log and link events, no network)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest

from dsa.certs import SwarmPKI
from dsa.protocol import acl, keys
from dsa.protocol.errors import SettingsError
from dsa.shells import session as zs
from dsa.shells.world_security import SecurityMonitor, WorldSecurity

FIXTURE = Path(__file__).parent / "fixtures" / "zenoh_acl_log.txt"
ROBOT2 = "bcace45c6beadd171f8717a09836cc90"
REVOKED3 = "372e1a7cd6fdc4504792e87c23a2e838"


@pytest.fixture
def security(tmp_path):
    pki = SwarmPKI.init(tmp_path / "pki", range(4))
    pki.revoke_robots([3])
    return WorldSecurity.load(str(pki.dir), keys.DEFAULT_SWARM)


def _fed(security, acl_log=True) -> dict:
    m = SecurityMonitor(security, ("tls/127.0.0.1:7447",), acl_log=acl_log)
    m._on_link(True, ROBOT2, "robot-2", "tls/10.0.0.2:40000")
    m._on_link(True, REVOKED3, "robot-3", "tls/10.0.0.2:40002")
    for line in FIXTURE.read_text(encoding="utf-8").splitlines():
        m._on_line(line)
    m._on_link(False, REVOKED3, "robot-3", "tls/10.0.0.2:40002")
    return m.report()


def test_the_report_names_every_refusal(security, capsys):
    r = _fed(security)
    assert r["tls"] and r["mutual_tls"] and r["access_control"] and r["warnings"] == []
    assert r["identities"] == {"robots": 3, "revoked": 1}
    assert r["handshakes_refused"] == {"certificate expired": 2, "no client certificate": 7,
                                       "not a TLS client (plain TCP?)": 2}
    assert r["handshake_errors"]["no client certificate"] == "peer sent no certificates"
    s = keys.DEFAULT_SWARM
    got = {(m["who"], m["action"], m["key"]): m["count"] for m in r["messages_refused"]}
    assert got == {
        ("robot 2", "Put", keys.cmd(s, 3)): 7, ("robot 2", "Put", keys.tick(s, 3)): 7,
        ("robot 2", "Put", keys.control(s)): 7, ("robot 2", "Declare Subscriber", keys.tick(s, 3)): 1,
        ("robot 2", "Declare Subscriber", keys.all_keys(s)): 1, ("robot 2", "Liveliness Token", keys.alive(s, 3)): 1,
        # the revoked certificate's lines carry only its node id: the name comes from its link
        ("revoked robot 3", "Put", keys.cmd(s, 3)): 1, ("revoked robot 3", "Put", keys.tick(s, 3)): 1,
        ("revoked robot 3", "Put", keys.control(s)): 1, ("revoked robot 3", "Declare Subscriber", keys.tick(s, 3)): 1,
        ("revoked robot 3", "Liveliness Token", keys.alive(s, 3)): 1,
    }
    assert [(u["zid"], u["who"]) for u in r["links_without_identity"]] == [(REVOKED3, "revoked robot 3")]
    links = {x["zid"]: x for x in r["links"]}
    assert links[REVOKED3]["closed_s"] is not None and links[ROBOT2]["closed_s"] is None
    assert r["summary"] == ("mutual TLS + access control: 2 links (1 without identity), 11 handshakes refused, "
                            "29 messages refused")
    err = capsys.readouterr().err
    assert err.count("Unknown token id") == 2 and "withdrawal of a refused liveliness token" in err


def test_without_the_acl_log_the_report_says_what_it_did_not_see(security):
    r = _fed(security, acl_log=False)  # (the lines still arrive here; the report must not pretend)
    assert r["messages_refused"] is None
    assert r["summary"].endswith("refused messages not read (--no-acl-log)")


@pytest.mark.parametrize("listen, mode, warned", [
    (("tcp/0.0.0.0:7447",), "router", True),
    (("tcp/192.168.1.10:7447", "tcp/127.0.0.1:7447"), "router", True),
    (("tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447"), "router", False),
    (("tcp/0.0.0.0:7447",), "client", False),  # joins another router: that one listens
])
def test_plain_tcp_beyond_loopback_is_warned_about(listen, mode, warned, capsys):
    m = SecurityMonitor(None, listen, mode)
    m.start()
    r = m.report()
    assert r["tls"] is False and bool(r["warnings"]) == warned
    assert ("without TLS" in capsys.readouterr().err) == warned
    if warned:
        assert r["warnings"][0].startswith(f"listening on {listen[0]} without TLS")


def test_which_endpoints_reach_beyond_loopback():
    assert zs.open_beyond_loopback(["tcp/127.0.0.1:1", "tcp/127.3.0.1:1", "tcp/[::1]:1", "tcp/localhost:1",
                                    "tls/0.0.0.0:1", "tcp/0.0.0.0:1", "tcp/[::]:1", "udp/10.0.0.1:1",
                                    "tcp/192.168.1.10:7447#iface=eth0"]) == \
        ["tcp/0.0.0.0:1", "tcp/[::]:1", "udp/10.0.0.1:1", "tcp/192.168.1.10:7447#iface=eth0"]


def test_loading_refuses_what_cannot_serve(tmp_path):
    pki = SwarmPKI.init(tmp_path / "pki", range(2), swarm="lab")
    sec = WorldSecurity.load(str(pki.dir), "lab")
    assert sec.identities.robots == {0: "robot-0", 1: "robot-1"}
    assert sec.access_control == acl.access_control(sec.identities)
    with pytest.raises(SettingsError, match="for swarm 'lab', not 'default'"):
        WorldSecurity.load(str(pki.dir), "default")
    pki.issue_world(days=1, now=dt.datetime.now(dt.UTC) - dt.timedelta(days=2))
    with pytest.raises(SettingsError, match="world's certificate expired"):
        WorldSecurity.load(str(pki.dir), "lab")
    robot_only = tmp_path / "r0"
    pki.bundle(robot_only, [0])
    with pytest.raises(SettingsError, match=r"no world\.pem"):
        WorldSecurity.load(str(robot_only), "lab")
