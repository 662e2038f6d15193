"""The swarm's certificates: one CA per swarm, one certificate per robot, one for the world.

Rules:
1. One directory holds a swarm's PKI, as `dsa certs` writes it and `--tls DIR` reads it::

       ca.pem  ca.key            the swarm's CA (ca.key never leaves this directory)
       world.pem  world.key      the world: serverAuth + clientAuth, names it is reached by
       robot-<id>.pem/.key       robot <id>: clientAuth only (it cannot pose as the world)
       swarm.json                who is who (protocol/acl.Identities) and every certificate

   The directory is 0700 and every key 0600; files are written atomically, and nothing is
   overwritten unless asked (`init --force`). `dsa certs bundle` copies out what one machine
   needs (a robot's computer never needs ca.key or another robot's key).
2. Keys are ECDSA P-256, signatures SHA-256 (fast handshakes on a RockPi; rustls, under
   Zenoh, accepts them). Certificates are short-lived (30 days by default): expiry is the
   one revocation that TLS itself enforces.
3. Revocation: Zenoh 1.10's TLS has no revocation list, so `revoke` drops the certificate's
   common name from swarm.json, and the world leaves it out of its access control: the
   certificate still completes a handshake, and the router then drops every message it
   sends and sends it nothing. A robot re-issued after that gets a new common name
   (protocol/acl.robot_cn). To refuse a certificate at the handshake, start a new CA.
4. Time is an argument (``now``): tests issue expired certificates without waiting.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import ipaddress
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from dsa.protocol import acl, keys
from dsa.protocol.errors import SettingsError

FORMAT = 1
INVENTORY = "swarm.json"
DEFAULT_DAYS = 30
DEFAULT_CA_DAYS = 3650
DEFAULT_WORLD_HOSTS = ("localhost", "127.0.0.1", "::1")
_BACKDATE = dt.timedelta(minutes=5)
"""Certificates start 5 minutes in the past, so a clock a little behind still accepts them."""


@dataclass(frozen=True)
class CertInfo:
    """One certificate as the inventory records it."""

    name: str
    """File stem: ca, world or robot-<id>."""
    cn: str
    serial: str
    not_before: str
    not_after: str
    """ISO 8601, UTC."""
    hosts: tuple[str, ...] = ()
    """The world's: the names and addresses in its certificate."""
    revoked_at: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "cn": self.cn, "serial": self.serial,
                             "not_before": self.not_before, "not_after": self.not_after}
        if self.hosts:
            d["hosts"] = list(self.hosts)
        if self.revoked_at:
            d["revoked_at"] = self.revoked_at
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CertInfo:
        return cls(d["name"], d["cn"], d["serial"], d["not_before"], d["not_after"], tuple(d.get("hosts", ())),
                   d.get("revoked_at"))

    def expired(self, now: dt.datetime) -> bool:
        return dt.datetime.fromisoformat(self.not_after) <= now


def _utc(now: dt.datetime | None) -> dt.datetime:
    now = now or dt.datetime.now(dt.UTC)
    return now if now.tzinfo else now.replace(tzinfo=dt.UTC)


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _usage(ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(digital_signature=True, key_cert_sign=ca, crl_sign=ca, content_commitment=False,
                         key_encipherment=False, data_encipherment=False, key_agreement=False,
                         encipher_only=False, decipher_only=False)


def _write(path: Path, data: bytes, mode: int) -> None:
    """Atomically: a temporary file in the same directory, chmod, then rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class SwarmPKI:
    """A swarm's certificate directory (Rule 1). Open an existing one with ``SwarmPKI(dir)``,
    create one with :meth:`init`."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.dir = Path(directory)
        inv = self.dir / INVENTORY
        if not inv.is_file():
            raise SettingsError(f"{self.dir} holds no swarm certificates (no {INVENTORY}): "
                                f"create them with `dsa certs init {self.dir} --robots N`")
        try:
            d = json.loads(inv.read_text())
            self.identities = acl.Identities.from_dict(d)
            self.certs = {k: CertInfo.from_dict(v) for k, v in d.get("certs", {}).items()}
            self.revoked_certs = [CertInfo.from_dict(v) for v in d.get("revoked_certs", [])]
        except (ValueError, KeyError, TypeError) as exc:
            raise SettingsError(f"{inv}: not a swarm inventory ({exc})") from None
        if d.get("format") != FORMAT:
            raise SettingsError(f"{inv}: inventory format {d.get('format')!r}, this dsa reads {FORMAT}")

    # --- creation -------------------------------------------------------------------------

    @classmethod
    def init(cls, directory: str | os.PathLike, robot_ids: Iterable[int], swarm: str = keys.DEFAULT_SWARM,
             world_hosts: Sequence[str] = DEFAULT_WORLD_HOSTS, days: float = DEFAULT_DAYS,
             ca_days: float = DEFAULT_CA_DAYS, now: dt.datetime | None = None, force: bool = False) -> SwarmPKI:
        """A new CA for ``swarm``, the world's certificate and one per robot."""
        keys.check_swarm(swarm)
        d = Path(directory)
        if (d / "ca.pem").exists() and not force:
            raise SettingsError(f"{d} already holds a swarm CA: use another directory, or --force to replace "
                                "it (every certificate it signed stops working)")
        d.mkdir(parents=True, exist_ok=True)
        os.chmod(d, 0o700)
        for old in list(d.glob("robot-*.pem")) + list(d.glob("robot-*.key")):
            old.unlink()
        now = _utc(now)
        key = ec.generate_private_key(ec.SECP256R1())
        cn = f"DSA swarm {swarm} CA"
        cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(_name(cn))
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - _BACKDATE).not_valid_after(now + dt.timedelta(days=ca_days))
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(_usage(ca=True), critical=True)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .sign(key, hashes.SHA256()))
        _write(d / "ca.key", _pem_key(key), 0o600)
        _write(d / "ca.pem", cert.public_bytes(serialization.Encoding.PEM), 0o644)
        inv = {"format": FORMAT, **acl.Identities(swarm).to_dict(),
               "certs": {"ca": _info("ca", cert).to_dict()}, "revoked_certs": []}
        _write(d / INVENTORY, json.dumps(inv, indent=1).encode(), 0o600)
        pki = cls(d)
        pki.issue_world(world_hosts, days=days, now=now)
        pki.issue_robots(robot_ids, days=days, now=now)
        return pki

    def issue_world(self, hosts: Sequence[str] = DEFAULT_WORLD_HOSTS, days: float = DEFAULT_DAYS,
                    now: dt.datetime | None = None) -> CertInfo:
        """(Re-)issue the world's certificate for the names and addresses agents reach it by
        (checked by every agent: verify_name_on_connect)."""
        if not hosts:
            raise SettingsError("the world's certificate needs at least one --world-host")
        info = self._issue(acl.WORLD, acl.WORLD, server=True, hosts=tuple(hosts), days=days, now=now)
        self._save()
        return info

    def issue_robots(self, robot_ids: Iterable[int], days: float = DEFAULT_DAYS,
                     now: dt.datetime | None = None) -> list[CertInfo]:
        """Issue (or renew) the certificates of ``robot_ids``. Renewing keeps the common name;
        a robot revoked before gets the next generation's (Rule 3)."""
        out = []
        robots = dict(self.identities.robots)
        for rid in robot_ids:
            keys.check_id(rid)
            cn = robots.get(rid) or acl.robot_cn(rid, self._next_generation(rid))
            out.append(self._issue(acl.robot_name(rid), cn, server=False, days=days, now=now))
            robots[rid] = cn
        self.identities = acl.Identities(self.identities.swarm, robots, self.identities.world,
                                         self.identities.revoked)
        self._save()
        return out

    def revoke_robots(self, robot_ids: Iterable[int], now: dt.datetime | None = None) -> list[str]:
        """Revoke the current certificates of ``robot_ids`` (Rule 3); returns their common names."""
        robots = dict(self.identities.robots)
        revoked = dict(self.identities.revoked)
        names = []
        for rid in robot_ids:
            cn = robots.pop(rid, None)
            if cn is None:
                raise SettingsError(f"robot {rid} has no valid certificate in {self.dir}")
            revoked[cn] = rid
            info = self.certs.pop(acl.robot_name(rid))
            self.revoked_certs.append(dataclasses.replace(info, revoked_at=_utc(now).isoformat()))
            for ext in (".pem", ".key"):
                with contextlib.suppress(OSError):
                    (self.dir / f"{acl.robot_name(rid)}{ext}").unlink()
            names.append(cn)
        self.identities = acl.Identities(self.identities.swarm, robots, self.identities.world, revoked)
        self._save()
        return names

    def bundle(self, out: str | os.PathLike, robot_ids: Iterable[int] = (), world: bool = False) -> list[Path]:
        """Copy what one machine needs into ``out`` (0700, keys 0600): the CA's certificate,
        the chosen robots' certificates and keys, and with ``world`` the world's and the
        inventory. Never the CA's key."""
        o = Path(out)
        if o.resolve() == self.dir.resolve():
            raise SettingsError("bundle into another directory than the swarm's own")
        o.mkdir(parents=True, exist_ok=True)
        os.chmod(o, 0o700)
        names = [acl.robot_name(rid) for rid in robot_ids] + ([acl.WORLD] if world else [])
        files = ["ca.pem"] + [f"{n}{ext}" for n in names for ext in (".pem", ".key")] + ([INVENTORY] if world else [])
        copied = []
        for f in files:
            src = self.dir / f
            if not src.is_file():
                raise SettingsError(f"{src} does not exist (issue it first)")
            mode = 0o644 if f.endswith(".pem") else 0o600
            _write(o / f, src.read_bytes(), mode)
            copied.append(o / f)
        return copied

    # --- reading --------------------------------------------------------------------------

    def rows(self, now: dt.datetime | None = None) -> list[dict[str, Any]]:
        """Every certificate with its status: valid, expired or revoked."""
        now = _utc(now)
        out = []
        for info in self.certs.values():
            out.append({**info.to_dict(), "status": "expired" if info.expired(now) else "valid"})
        for info in self.revoked_certs:
            out.append({**info.to_dict(), "status": "revoked"})
        return out

    # --- internals ------------------------------------------------------------------------

    def _next_generation(self, rid: int) -> int:
        gens = [parsed[1] for cn, r in self.identities.revoked.items()
                if r == rid and (parsed := acl.parse_robot_cn(cn)) is not None]
        return max(gens, default=0) + 1

    def _ca(self) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
        ca_key = self.dir / "ca.key"
        if not ca_key.is_file():
            raise SettingsError(f"{self.dir} has no ca.key: issue certificates where the CA's key is kept")
        cert = x509.load_pem_x509_certificate((self.dir / "ca.pem").read_bytes())
        key = serialization.load_pem_private_key(ca_key.read_bytes(), password=None)
        return cert, key  # type: ignore[return-value]  # the CA key is the EC key init() wrote

    def _issue(self, name: str, cn: str, server: bool, days: float, now: dt.datetime | None,
               hosts: tuple[str, ...] = ()) -> CertInfo:
        if not days > 0:
            raise SettingsError(f"--days must be > 0, not {days}")
        now = _utc(now)
        ca, ca_key = self._ca()
        key = ec.generate_private_key(ec.SECP256R1())
        usage = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH] if server \
            else [ExtendedKeyUsageOID.CLIENT_AUTH]
        b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca.subject)
             .public_key(key.public_key()).serial_number(x509.random_serial_number())
             .not_valid_before(now - _BACKDATE).not_valid_after(now + dt.timedelta(days=days))
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(_usage(ca=False), critical=True)
             .add_extension(x509.ExtendedKeyUsage(usage), critical=False)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
        if hosts:
            b = b.add_extension(x509.SubjectAlternativeName([_san(h) for h in hosts]), critical=False)
        cert = b.sign(ca_key, hashes.SHA256())
        _write(self.dir / f"{name}.key", _pem_key(key), 0o600)
        _write(self.dir / f"{name}.pem", cert.public_bytes(serialization.Encoding.PEM), 0o644)
        info = _info(name, cert, hosts)
        self.certs[name] = info
        return info

    def _save(self) -> None:
        inv = {"format": FORMAT, **self.identities.to_dict(),
               "certs": {k: v.to_dict() for k, v in sorted(self.certs.items())},
               "revoked_certs": [v.to_dict() for v in self.revoked_certs]}
        _write(self.dir / INVENTORY, json.dumps(inv, indent=1).encode(), 0o600)


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _info(name: str, cert: x509.Certificate, hosts: tuple[str, ...] = ()) -> CertInfo:
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    return CertInfo(name, str(cn), format(cert.serial_number, "x"), cert.not_valid_before_utc.isoformat(),
                    cert.not_valid_after_utc.isoformat(), hosts)


