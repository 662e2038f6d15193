"""Tamper-evident frames: a keyed BLAKE2b tag over every payload on the Zenoh path (sans-IO).

The codecs (protocol/framecodec.py) turn frames into bytes; this module wraps those bytes,
whatever codec made them, in a small envelope:

    b"DS" | tick (int64, little-endian) | sender (8 bytes) | tag (16 bytes) | payload

    tag = BLAKE2b-128(key=secret, person=b"dsa-seal-v1")(run_id | key_expr | tick | sender | payload)

Rules:
1. A bit flip anywhere, a frame sealed for another key (another robot, another swarm), for
   another run (a replay from an earlier run: a new run_id per world start) or with another
   secret (a forger) fails :meth:`Seal.open` with ProtocolError, like any malformed frame:
   the receiver counts it and drops it.
2. Replays within a run carry their old tick: receivers accept a tick frame only if its tick
   is newer than the last one they stepped, and a command only for the tick being collected.
   The sealed tick must equal the tick inside the payload (checked by the shells).
3. ``sender`` is the sender's incarnation (8 random bytes per agent start; zeros for the
   world): the world binds a robot to the first incarnation that commands it, so a second
   agent claiming a live id is refused instead of mixed in.
4. Without a secret (``b""``) the tag still catches corruption, cross-key and cross-run
   replays, but anyone who can reach the router can forge frames: `dsa run` always makes a
   per-run secret and hands it to its agents on stdin, never in argv.

Cost: one ``hashlib.blake2b.copy()`` + ``update`` + ``digest`` per frame (bench/seal.py).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct

from dsa.protocol.wire import ProtocolError

MAGIC = b"DS"
PERSON = b"dsa-seal-v1"
TAG_BYTES = 16
SENDER_BYTES = 8
WORLD_SENDER = bytes(SENDER_BYTES)
_HEAD = struct.Struct("<2sq8s16s")
HEADER_BYTES = _HEAD.size
"""Envelope overhead per frame [bytes] (2 + 8 + 8 + 16 = 34)."""
SECRET_ENV = "DSA_SECRET"
"""Environment variable with the swarm secret (hex) for `dsa world` / `dsa agent` by hand."""


def new_secret() -> bytes:
    """A fresh per-run secret (32 random bytes)."""
    return os.urandom(32)


def new_run_id() -> bytes:
    """A fresh run id (16 random bytes): frames of one run never verify in another."""
    return os.urandom(16)


def new_sender() -> bytes:
    """An agent incarnation (8 random bytes)."""
    return os.urandom(SENDER_BYTES)


def parse_secret(text: str | bytes) -> bytes:
    """A secret from text: hex if it is hex (the form `dsa run` and new_secret() use), else
    its UTF-8 bytes; longer than BLAKE2b's 64-byte key limit: hashed down to 32 bytes."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="surrogateescape")
    text = text.strip()
    if not text:
        raise ValueError("the swarm secret is empty")
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raw = text.encode("utf-8", errors="surrogateescape")
    return raw if len(raw) <= 64 else hashlib.blake2b(raw, digest_size=32).digest()


class Seal:
    """Seals and opens the frames of one run. ``Seal(secret, run_id)``; thread-safe."""

    __slots__ = ("_base", "_keys", "authenticated", "run_id")

    def __init__(self, secret: bytes = b"", run_id: bytes = b"") -> None:
        if len(secret) > 64:
            raise ValueError("secret longer than 64 bytes: use parse_secret")
        self.run_id = bytes(run_id)
        self.authenticated = bool(secret)
        """False without a secret: corruption and replays are caught, forgeries are not."""
        self._base = hashlib.blake2b(key=secret, digest_size=TAG_BYTES, person=PERSON)
        self._base.update(len(self.run_id).to_bytes(1, "little") + self.run_id)
        self._keys: dict[str, bytes] = {}

    def _key(self, key: str) -> bytes:
        kb = self._keys.get(key)
        if kb is None:
            raw = key.encode()
            kb = len(raw).to_bytes(2, "little") + raw
            if len(self._keys) < 65536:
                self._keys[key] = kb
        return kb

    def _tag(self, key: str, head: bytes, payload: bytes) -> bytes:
        h = self._base.copy()
        h.update(self._key(key))
        h.update(head)
        h.update(payload)
        return h.digest()

    def seal(self, key: str, tick: int, payload: bytes, sender: bytes = WORLD_SENDER) -> bytes:
        """``payload`` (encoded bytes) in its envelope, for Zenoh key expression ``key``."""
        head = tick.to_bytes(8, "little", signed=True) + sender
        return MAGIC + head + self._tag(key, head, payload) + payload

    def open(self, key: str, data: bytes) -> tuple[int, bytes, bytes]:
        """(tick, sender, payload) of an envelope received on ``key``; ProtocolError if it is
        not one, or its tag does not verify."""
        if len(data) < HEADER_BYTES or data[:2] != MAGIC:
            raise ProtocolError("not a sealed frame")
        _, tick, sender, tag = _HEAD.unpack_from(data)
        payload = data[HEADER_BYTES:]
        if not hmac.compare_digest(tag, self._tag(key, data[2:18], payload)):
            raise ProtocolError("seal does not verify (corrupted, forged or from another run)")
        return tick, sender, payload


def peek_payload(data: bytes) -> bytes:
    """The payload of an envelope, unverified (for tools that only read, such as tests)."""
    if len(data) < HEADER_BYTES or data[:2] != MAGIC:
        raise ProtocolError("not a sealed frame")
    return data[HEADER_BYTES:]


def peek_tick(data: bytes) -> int:
    """The sealed tick, unverified."""
    if len(data) < HEADER_BYTES or data[:2] != MAGIC:
        raise ProtocolError("not a sealed frame")
    return _HEAD.unpack_from(data)[1]
