"""The swarm over mutual TLS with access control: across network namespaces (as
tests/test_zenoh_netns.py) and on loopback.

The network tests stand three machines up (the world's and two hosts) and check what
issue #20 asks: a swarm over TLS converges, bit for bit as `dsa sim`; a client without a
certificate cannot connect; robot 2's certificate cannot publish robot 3's command, a tick
frame or the control message, nor read another robot's ticks; a revoked or an expired
certificate is refused; and each refusal is in the world's report. The attacks run while
the world waits for its last robots, and the run that follows must still equal `dsa sim`.
"""

from __future__ import annotations

import datetime as dt
import json
import shutil
import subprocess
import sys

import pytest

from dsa.certs import SwarmPKI
from dsa.protocol import keys
from tests.netns_helpers import hosts, in_ns
from tests.zenoh_helpers import ROOT, comparable, dsa, endpoint, sim_json, wait_for

PORT = 7447
CONVERGING = ["--robots", "4", "--arena", "3", "--seed", "1", "--duration", "25"]
"""4 robots that converge (dsa sim: t_conv 7.8 s, r_error 0.008 m at 25 s)."""


def _robot_links(sec: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for link in sec["links"]:
        out.setdefault(link["cn"], []).append(link)
    return out


@pytest.mark.e2e
@pytest.mark.netns
def test_tls_swarm_converges_across_hosts(procs, tmp_path):
    with hosts(2) as (world_ns, (h1, h2)):
        pki = SwarmPKI.init(tmp_path / "pki", range(4), world_hosts=[h1.world_addr, h2.world_addr])
        pki.bundle(tmp_path / "world", world=True)
        pki.bundle(tmp_path / "h1", [0, 1])
        pki.bundle(tmp_path / "h2", [2, 3])
        listen = [a for h in (h1, h2) for a in ("--zenoh-listen", f"tls/{h.world_addr}:{PORT}")]
        world = procs.start(in_ns(world_ns, "-m", "dsa.cli", "world", "--tls", str(tmp_path / "world"), *listen,
                                  "--json", "--require-all", *CONVERGING), tmp_path, "world")
        for h, ids, d in ((h1, "0-1", "h1"), (h2, "2-3", "h2")):
            procs.start(in_ns(h.ns, "-m", "dsa", "agent", "--ids", ids, "--tls", str(tmp_path / d),
                              "--connect", f"tls/{h.world_addr}:{PORT}", "-v"), tmp_path, f"agents-{d}")
        assert world.wait(timeout=400) == 0, world.stderr()
        procs.kill_all()
    r = json.loads(world.stdout())
    assert comparable(r) == comparable(sim_json(*CONVERGING))
    assert r["t_conv_s"] is not None and r["t_conv_s"] < 25 and r["r_error_m"] < 0.04
    sec = r["security"]
    assert sec["tls"] and sec["mutual_tls"] and sec["access_control"]
    links = _robot_links(sec)
    assert sorted(links) == ["robot-0", "robot-1", "robot-2", "robot-3"]
    for cn, ls in links.items():
        rid = int(cn.split("-")[1])
        subnet = h1 if rid < 2 else h2
        assert [(x["who"], x["remote"].split(":")[0]) for x in ls] == [(f"robot {rid}", f"tls/{subnet.addr}")]
    assert sec["messages_refused"] == [] and sec["handshakes_refused"] == {} and sec["links_without_identity"] == []
    assert r["zenoh"]["garbage_dropped_by_world"] == {"cmd": 0, "other": 0}


@pytest.mark.e2e
@pytest.mark.netns
def test_refusals_across_hosts_are_in_the_world_report(procs, tmp_path):
    """Host 1 runs the swarm's robots. Host 2 has robot 2's certificate (stolen), an expired
    certificate of robot 1, robot 3's revoked certificate, a certificate from another CA (with
    the swarm's CA certificate, which is public), no certificate at all, and plain TCP.
    The world waits for all four robots; robots 0 and 2 join, host 2 attacks, then robots 1
    and 3 join with their current certificates (robot 1 renewed, robot 3 re-issued)."""
    now = dt.datetime.now(dt.UTC)
    with hosts(2) as (world_ns, (h1, h2)):
        pki = SwarmPKI.init(tmp_path / "pki", range(4), world_hosts=[h1.world_addr, h2.world_addr])
        pki.issue_robots([1], days=1, now=now - dt.timedelta(days=3))
        pki.bundle(tmp_path / "expired", [1])
        pki.issue_robots([1])  # renewed: same name, valid
        pki.bundle(tmp_path / "revoked", [3])
        assert pki.revoke_robots([3]) == ["robot-3"]
        assert [c.cn for c in pki.issue_robots([3])] == ["robot-3.2"]
        pki.bundle(tmp_path / "stolen", [2])
        pki.bundle(tmp_path / "world", world=True)
        pki.bundle(tmp_path / "h1", range(4))
        other = SwarmPKI.init(tmp_path / "other", [2], swarm="other")  # a certificate from another CA, with ours
        other.bundle(tmp_path / "foreign", [2])
        shutil.copy(pki.dir / "ca.pem", tmp_path / "foreign" / "ca.pem")
        ep1, ep2 = f"tls/{h1.world_addr}:{PORT}", f"tls/{h2.world_addr}:{PORT}"
        world = procs.start(in_ns(world_ns, "-m", "dsa.cli", "world", "--tls", str(tmp_path / "world"),
                                  "--zenoh-listen", ep1, "--zenoh-listen", ep2, "--json", "--require-all",
                                  "--join-timeout", "600", *CONVERGING), tmp_path, "world")
        wait_for(lambda: "waiting for agents" in world.stderr(), 120, "the world to listen")

        def agent(h, ids, d, ep, *extra, name):
            return procs.start(in_ns(h.ns, "-m", "dsa", "agent", "--ids", ids, "--tls", str(tmp_path / d), "--connect", ep,
                                     "-v", *extra), tmp_path, name)

        agent(h1, "0,2", "h1", ep1, name="robots-0-2")
        attacks = {
            "intruder": procs.start(in_ns(h2.ns, "-m", "tests.tls_intruder", "--tls", str(tmp_path / "stolen"),
                                          "--as", "2", "--target", "3", "--connect", ep2, "--seconds", "2",
                                          "--open-timeout-ms", "30000"), tmp_path, "intruder"),
            "no-cert": procs.start(in_ns(h2.ns, "-m", "tests.tls_intruder", "--tls", str(tmp_path / "stolen"),
                                         "--no-cert", "--connect", ep2, "--open-timeout-ms", "6000"), tmp_path, "nocert"),
            "plain": procs.start(in_ns(h2.ns, "-m", "tests.tls_intruder", "--connect", f"tcp/{h2.world_addr}:{PORT}",
                                       "--open-timeout-ms", "6000"), tmp_path, "plain"),
            "foreign": procs.start(in_ns(h2.ns, "-m", "tests.tls_intruder", "--tls", str(tmp_path / "foreign"),
                                         "--as", "2", "--connect", ep2, "--open-timeout-ms", "6000"), tmp_path, "foreign"),
            "expired": agent(h2, "1", "expired", ep2, "--config-timeout", "8", name="expired-1"),
            "revoked": agent(h2, "3", "revoked", ep2, "--config-timeout", "8", name="revoked-3"),
        }
        codes = {k: p.wait(timeout=300) for k, p in attacks.items()}
        assert codes == {"intruder": 0, "no-cert": 0, "plain": 0, "foreign": 0, "expired": 1, "revoked": 1}, codes
        agent(h1, "1,3", "h1", ep1, name="robots-1-3")
        assert world.wait(timeout=400) == 0, world.stderr()
        procs.kill_all()
    r = json.loads(world.stdout())
    stolen = json.loads(attacks["intruder"].stdout().strip().splitlines()[-1])
    assert stolen["opened"] and stolen["rounds"] >= 10
    assert stolen["received_ticks"] == 0 and stolen["received_any"] == 0  # read nothing of robot 3, or of anyone
    assert stolen["config_replies"] == 1  # robot 2 may read the run config
    for k in ("no-cert", "plain", "foreign"):
        assert json.loads(attacks[k].stdout())["opened"] is False
    assert "Unable to connect" in attacks["expired"].stderr()
    assert "no run config" in attacks["revoked"].stderr()

    # the attacks changed nothing: the run equals dsa sim, nothing forged reached the world
    assert r["faults"]["never_joined"] == []
    assert comparable(r) == comparable(sim_json(*CONVERGING))
    z = r["zenoh"]
    assert z["garbage_dropped_by_world"] == {"cmd": 0, "other": 0}
    assert z["unexpected_commands"] == 0 and z["unknown_liveliness_tokens"] == 0

    # and every refusal is in the report
    sec = r["security"]
    hs = sec["handshakes_refused"]
    assert hs.get("no client certificate", 0) >= 1, hs
    assert hs.get("certificate expired", 0) >= 1, hs
    assert hs.get("not a TLS client (plain TCP?)", 0) >= 1, hs
    assert hs.get("certificate not issued by the swarm CA", 0) >= 1, hs
    assert "other TLS error" not in hs, sec["handshake_errors"]["other TLS error"]  # a refusal the report cannot name
    # under load an attacker may give up mid-handshake (its process ends): named, and nothing else
    cut_short = {"client left during the handshake", "handshake not finished in time (a client too slow, or gone)"}
    assert set(hs) - cut_short == {"no client certificate", "certificate expired", "not a TLS client (plain TCP?)",
                                   "certificate not issued by the swarm CA"}, (hs, sec.get("handshake_errors"))
    links = _robot_links(sec)
    assert sorted(links) == ["robot-0", "robot-1", "robot-2", "robot-3", "robot-3.2"]
    assert sorted(x["remote"].split(":")[0] for x in links["robot-2"]) == [f"tls/{h1.addr}", f"tls/{h2.addr}"]
    assert [(x["who"], x["remote"].split(":")[0]) for x in links["robot-3"]] == [("revoked robot 3", f"tls/{h2.addr}")]
    assert [x["who"] for x in links["robot-3.2"]] == ["robot 3"]
    assert [x["who"] for x in sec["links_without_identity"]] == ["revoked robot 3"]
    intruder_zid = next(x["zid"] for x in links["robot-2"] if x["remote"].startswith(f"tls/{h2.addr}:"))
    refused = {(m["action"], m["flow"], m["key"]): m for m in sec["messages_refused"] if m["zid"] == intruder_zid}
    s = keys.DEFAULT_SWARM
    for key in (keys.cmd(s, 3), keys.tick(s, 3), keys.control(s)):
        m = refused.pop(("Put", "ingress", key))
        assert m["cn"] == "robot-2" and m["who"] == "robot 2"
        # every one that reached the router is refused; under load the intruder's own session
        # may drop a few puts before they leave (congestion control DROP), never add one
        assert stolen["rounds"] // 2 <= m["count"] <= stolen["rounds"], (key, m, stolen)
    assert refused.pop(("Declare Subscriber", "ingress", keys.tick(s, 3)))["count"] == 1
    assert refused.pop(("Declare Subscriber", "ingress", keys.all_keys(s)))["count"] == 1
    assert refused.pop(("Liveliness Token", "ingress", keys.alive(s, 3)))["count"] == 1
    assert refused == {}, refused
    legit = {m["zid"] for m in sec["messages_refused"]} - {intruder_zid, *(x["zid"] for x in links["robot-3"])}
    assert legit == set(), sec["messages_refused"]  # the swarm's own robots were refused nothing


@pytest.mark.e2e
@pytest.mark.netns
def test_world_warns_when_it_listens_beyond_loopback_without_tls(procs, tmp_path):
    with hosts(1) as (world_ns, (h1,)):
        quick = ["--robots", "1", "--duration", "0.1", "--join-timeout", "60", "--json"]
        for name, ep in (("open", f"tcp/{h1.world_addr}:{PORT}"), ("loopback", "tcp/127.0.0.1:7447")):
            p = procs.start(in_ns(world_ns, "-m", "dsa.cli", "world", "--zenoh-listen", ep, *quick), tmp_path, name)
            # one robot joins, so that the run has a result (a run no robot joined exits 1 with no JSON)
            a = procs.start(in_ns(world_ns, "-m", "dsa", "agent", "--ids", "0", "--connect", ep), tmp_path, f"{name}-agent")
            assert p.wait(timeout=120) == 0, p.stderr()
            a.wait(timeout=60)
            sec = json.loads(p.stdout())["security"]
            assert sec["tls"] is False
            if name == "open":
                assert "without TLS" in p.stderr() and len(sec["warnings"]) == 1 and ep in sec["warnings"][0]
            else:
                assert "without TLS" not in p.stderr() and sec["warnings"] == []


# --- on loopback --------------------------------------------------------------------------------


@pytest.fixture
def pki(tmp_path):
    return SwarmPKI.init(tmp_path / "pki", range(3))


@pytest.mark.e2e
def test_dsa_run_over_tls_matches_dsa_sim(pki):
    args = ["--robots", "3", "--duration", "5", "--seed", "2"]
    r = json.loads(dsa("run", "--tls", str(pki.dir), "--json", *args).stdout)
    assert comparable(r) == comparable(sim_json(*args))
    sec = r["security"]
    assert sorted((x["cn"], x["who"]) for x in sec["links"]) == [(f"robot-{i}", f"robot {i}") for i in range(3)]
    assert all(x["remote"].startswith("tls/127.0.0.1:") for x in sec["links"])
    assert sec["messages_refused"] == [] and sec["handshakes_refused"] == {}
    assert r["security_summary"].startswith("mutual TLS + access control: 3 links")


def test_a_robot_certificate_cannot_pose_as_the_world(procs, pki, tmp_path):
    """A router that shows robot 1's certificate (signed by the swarm's CA, but clientAuth
    only and not named for this address) is refused by the agents."""
    ep = endpoint().replace("tcp/", "tls/")
    rogue = procs.start(["-c", (
        "import sys, time\n"
        "from dsa.shells import session as zs\n"
        f"t = zs.TLSSettings(ca={str(pki.dir / 'ca.pem')!r}, cert={str(pki.dir / 'robot-1.pem')!r}, "
        f"key={str(pki.dir / 'robot-1.key')!r})\n"
        f"with zs.opened(zs.SessionSettings(mode='router', listen=({ep!r},), tls=t)):\n"
        "    print('ready', flush=True); time.sleep(60)\n")], tmp_path, "rogue")
    wait_for(lambda: "ready" in rogue.stdout(), 60, "the rogue router")
    agent = procs.start(["-m", "dsa", "agent", "--id", "0", "--tls", str(pki.dir), "--connect", ep, "--config-timeout", "4"],
                        tmp_path, "agent")
    assert agent.wait(timeout=120) == 1
    assert "Unable to connect" in agent.stderr()
    assert f"cannot connect to {ep}: invalid peer certificate" in agent.stderr()  # and it says why


@pytest.mark.parametrize("argv, message", [
    (["agent", "--id", "0", "--tls", "{pki}", "--connect", "tcp/127.0.0.1:7447"], "is not TLS"),
    (["agent", "--id", "0", "--connect", "tls/127.0.0.1:7447"], "needs TLS settings"),
    (["agent", "--ids", "0-1", "--batch", "--tls", "{pki}"], "--batch is not available with --tls"),
    (["agent", "--id", "5", "--tls", "{pki}"], "no robot-5.pem"),
    (["run", "--tls", "{pki}", "--robots", "5"], "no certificate for robots [3, 4]"),
    (["run", "--tls", "{pki}", "--robots", "2", "--agents-per-process", "2", "--batch"], "--batch is not available"),
    (["world", "--tls", "{pki}", "--swarm", "other"], "for swarm 'default', not 'other'"),
    (["world", "--tls", "{pki}", "--zenoh-listen", "tcp/127.0.0.1:7447"], "is not TLS"),
    (["world", "--tls", "{tmp}"], "no ca.pem"),
])
def test_tls_settings_that_cannot_work_fail_at_start(pki, tmp_path, argv, message):
    argv = [a.format(pki=pki.dir, tmp=tmp_path) for a in argv]
    p = subprocess.run([sys.executable, "-m", "dsa.cli", *argv], capture_output=True, text=True, timeout=120,
                       cwd=ROOT, stdin=subprocess.DEVNULL, check=False)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr
