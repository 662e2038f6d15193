"""deploy/certs.py and `dsa certs`: the swarm's CA, its certificates, their files and revocation."""

from __future__ import annotations

import datetime as dt
import json
import stat

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from dsa.certs import SwarmPKI
from dsa.cli import main as dsa_main
from dsa.protocol import acl
from dsa.protocol.errors import SettingsError
from dsa.shells import session as zs

NOW = dt.datetime(2026, 12, 16, 12, 0, tzinfo=dt.UTC)


def _cert(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def pki(tmp_path):
    return SwarmPKI.init(tmp_path / "pki", range(3), swarm="lab", world_hosts=("world.lab", "10.0.0.1"), now=NOW)


def test_one_ca_signs_the_world_and_every_robot(pki):
    d = pki.dir
    ca = _cert(d / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert "lab" in ca.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    for name, cn, usages in [("world", "world", {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}),
                             *((f"robot-{i}", f"robot-{i}", {ExtendedKeyUsageOID.CLIENT_AUTH}) for i in range(3))]:
        c = _cert(d / f"{name}.pem")
        c.verify_directly_issued_by(ca)
        assert c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == cn
        assert set(c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == usages
        assert not c.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert c.not_valid_after_utc - NOW == dt.timedelta(days=30)
    san = _cert(d / "world.pem").extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["world.lab"]
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["10.0.0.1"]
    assert pki.identities == acl.Identities("lab", robots={0: "robot-0", 1: "robot-1", 2: "robot-2"})


def test_keys_are_private_and_the_directory_too(pki):
    assert _mode(pki.dir) == 0o700
    keys_ = sorted(pki.dir.glob("*.key"))
    assert [k.name for k in keys_] == ["ca.key", "robot-0.key", "robot-1.key", "robot-2.key", "world.key"]
    assert all(_mode(k) == 0o600 for k in keys_)
    assert _mode(pki.dir / "swarm.json") == 0o600
    assert not list(pki.dir.glob(".*"))  # no temporary file left behind


def test_tls_settings_refuse_a_key_others_can_read(pki):
    assert zs.TLSSettings.from_dir(pki.dir, "robot-1").key.endswith("robot-1.key")
    (pki.dir / "robot-1.key").chmod(0o640)
    with pytest.raises(SettingsError, match="chmod 600"):
        zs.TLSSettings.from_dir(pki.dir, "robot-1")
    with pytest.raises(SettingsError, match=r"robot-7\.pem"):
        zs.TLSSettings.from_dir(pki.dir, "robot-7")


def test_init_never_overwrites_a_ca_unless_forced(pki):
    before = (pki.dir / "ca.pem").read_bytes()
    with pytest.raises(SettingsError, match="already holds a swarm CA"):
        SwarmPKI.init(pki.dir, range(2), swarm="lab")
    assert (pki.dir / "ca.pem").read_bytes() == before
    again = SwarmPKI.init(pki.dir, range(2), swarm="lab", force=True)
    assert (pki.dir / "ca.pem").read_bytes() != before
    assert sorted(again.identities.robots) == [0, 1] and not (pki.dir / "robot-2.pem").exists()


def test_revoke_then_reissue_gives_a_new_name(pki):
    old = _cert(pki.dir / "robot-1.pem")
    assert pki.revoke_robots([1], now=NOW) == ["robot-1"]
    assert not (pki.dir / "robot-1.pem").exists() and not (pki.dir / "robot-1.key").exists()
    assert pki.identities.revoked == {"robot-1": 1} and 1 not in pki.identities.robots
    pki.issue_robots([1], now=NOW)
    new = _cert(pki.dir / "robot-1.pem")
    assert new.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "robot-1.2"
    assert new.serial_number != old.serial_number
    pki.revoke_robots([1], now=NOW)
    pki.issue_robots([1], now=NOW)
    assert SwarmPKI(pki.dir).identities.robots[1] == "robot-1.3"  # and it was saved
    rows = {(r["cn"], r["status"]) for r in pki.rows(now=NOW)}
    assert {("robot-1", "revoked"), ("robot-1.2", "revoked"), ("robot-1.3", "valid")} <= rows
    with pytest.raises(SettingsError):
        pki.revoke_robots([7])


def test_renewal_keeps_the_name_and_expiry_is_reported(pki):
    pki.issue_robots([2], days=1, now=NOW - dt.timedelta(days=5))
    assert pki.identities.robots[2] == "robot-2"
    status = {r["name"]: r["status"] for r in pki.rows(now=NOW)}
    assert status["robot-2"] == "expired" and status["robot-0"] == "valid"


def test_bundle_copies_only_what_one_machine_needs(pki, tmp_path):
    files = pki.bundle(tmp_path / "r1", [1])
    assert sorted(f.name for f in files) == ["ca.pem", "robot-1.key", "robot-1.pem"]
    assert _mode(tmp_path / "r1") == 0o700 and _mode(tmp_path / "r1" / "robot-1.key") == 0o600
    w = pki.bundle(tmp_path / "w", world=True)
    assert sorted(f.name for f in w) == ["ca.pem", "swarm.json", "world.key", "world.pem"]
    with pytest.raises(SettingsError):
        pki.bundle(pki.dir, [1])


def test_dsa_certs_command_line(tmp_path, capsys):
    d = tmp_path / "pki"
    assert dsa_main(["certs", "init", str(d), "--robots", "2", "--swarm", "lab", "--world-host", "10.0.0.1"]) == 0
    assert dsa_main(["certs", "revoke", str(d), "--ids", "1"]) == 0
    assert dsa_main(["certs", "issue", str(d), "--ids", "1-2"]) == 0
    capsys.readouterr()
    assert dsa_main(["certs", "show", str(d), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["swarm"] == "lab"
    assert {(r["cn"], r["status"]) for r in shown["certificates"]} >= {("robot-1", "revoked"), ("robot-1.2", "valid"),
                                                                        ("robot-2", "valid"), ("world", "valid")}
    assert dsa_main(["certs", "acl", str(d)]) == 0
    cfg = json.loads(capsys.readouterr().out)["access_control"]
    assert cfg == acl.access_control(SwarmPKI(d).identities)
    assert dsa_main(["certs", "init", str(d), "--robots", "2"]) == 2  # refuses to overwrite: one line, exit 2
    assert "already holds a swarm CA" in capsys.readouterr().err
    assert dsa_main(["certs", "show", str(tmp_path / "nothing")]) == 2
