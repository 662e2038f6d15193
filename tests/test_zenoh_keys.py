"""protocol/keys.py: one namespace per swarm, validated names, strict parsing."""

from __future__ import annotations

import pytest

from dsa.protocol import keys
from dsa.protocol.wire import ProtocolError


def test_layout():
    assert keys.tick("s1", 3) == "dsa/s1/tick/3"
    assert keys.cmd("s1", 3) == "dsa/s1/cmd/3"
    assert keys.alive("s1", 3) == "dsa/s1/alive/3"
    assert keys.control("s1") == "dsa/s1/control"
    assert keys.config("s1") == "dsa/s1/config"
    assert keys.world_alive("s1") == "dsa/s1/world"
    assert keys.all_keys("s1") == "dsa/s1/**"
    assert keys.cmd_all("s1") == "dsa/s1/cmd/*" and keys.alive_all("s1") == "dsa/s1/alive/*"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a b", "x" * 65, "$*", "é", None, 3])
def test_bad_swarm_names(bad):
    with pytest.raises(keys.KeyExprError):
        keys.tick(bad, 0)


@pytest.mark.parametrize("bad", [-1, 65536, True, 1.0, "3"])
def test_bad_ids(bad):
    with pytest.raises(ProtocolError):
        keys.cmd("s", bad)


def test_parse_round_trip_and_rejects():
    for k in (keys.tick("a", 0), keys.cmd("a", 65535), keys.alive("a", 12)):
        kind, rid = keys.parse("a", k)
        assert getattr(keys, kind)("a", rid) == k
    assert keys.parse("a", keys.control("a")) == ("control", None)
    assert keys.robot_of("a", "dsa/a/cmd/7", "cmd") == 7
    for bad in ("dsa/b/cmd/1", "dsa/a/cmd/01", "dsa/a/cmd/x", "dsa/a/cmd/1/2", "dsa/a/foo", "dsa/a/cmd/70000",
                "dsa/ab/cmd/1", "dsa/a"):
        with pytest.raises(keys.KeyExprError):
            keys.parse("a", bad)
    with pytest.raises(keys.KeyExprError):
        keys.robot_of("a", "dsa/a/tick/1", "cmd")


def test_swarms_do_not_overlap():
    """No key of swarm a is matched by swarm ab's catch-all and vice versa (prefix is a full chunk)."""
    assert not keys.tick("a", 1).startswith(keys.prefix("ab") + "/")
    assert not keys.tick("ab", 1).startswith(keys.prefix("a") + "/")


def test_host_keys():
    assert keys.host_alive("s", 3, 7) == "dsa/s/host/3/3-7"
    assert keys.parse_host("s", "dsa/s/host/3/3-7") == (3, 3, 7)
    assert keys.host_tick("s", 3) == "dsa/s/htick/3" and keys.host_cmd("s", 3) == "dsa/s/hcmd/3"
    for bad in ("dsa/s/host/3/4-7", "dsa/s/host/3/3-2", "dsa/s/host/3/3", "dsa/s/host/x/x-y", "dsa/t/host/3/3-7"):
        with pytest.raises(keys.KeyExprError):
            keys.parse_host("s", bad)
    with pytest.raises(keys.KeyExprError):
        keys.host_alive("s", 5, 4)
