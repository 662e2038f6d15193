"""protocol/seal.py: a bit flip, a forgery, a frame for another key or run, and a replay are
never accepted (sans-IO: no sockets)."""

from __future__ import annotations

import random

import pytest

from dsa.protocol import framecodec as fc
from dsa.protocol import seal
from dsa.protocol.frames import Command, ObjectKind, Sighting, TickFrame
from dsa.protocol.wire import ProtocolError

KEY = "dsa/default/tick/3"


def _frame(tick: int = 7) -> bytes:
    return fc.encode_tick(TickFrame(3, tick, tick / 60, 1 / 60, (0.1, -0.2), (Sighting(ObjectKind.ROBOT, 1, (0.3, 0.1)),)))


def test_round_trip_gives_tick_sender_and_payload():
    s = seal.Seal(b"k" * 32, b"run-1")
    payload = _frame()
    sender = seal.new_sender()
    env = s.seal(KEY, 7, payload, sender)
    assert len(env) == len(payload) + seal.HEADER_BYTES == len(payload) + 34
    assert s.open(KEY, env) == (7, sender, payload)
    assert seal.peek_payload(env) == payload and seal.peek_tick(env) == 7


def test_every_single_bit_flip_is_rejected():
    s = seal.Seal(b"secret", b"run")
    env = s.seal(KEY, 123, _frame(123))
    for i in range(len(env) * 8):
        bad = bytearray(env)
        bad[i // 8] ^= 1 << (i % 8)
        with pytest.raises(ProtocolError):
            s.open(KEY, bytes(bad))


@pytest.mark.parametrize("what", ["key", "run", "secret", "truncated", "empty", "plain", "random"])
def test_forged_or_misdirected_frames_are_rejected(what):
    s = seal.Seal(b"secret", b"run-a")
    env = s.seal(KEY, 5, _frame(5))
    rnd = random.Random(what)
    cases = {
        "key": lambda: s.open("dsa/default/tick/4", env),  # robot 3's frame replayed to robot 4
        "run": lambda: seal.Seal(b"secret", b"run-b").open(KEY, env),  # an earlier run's frame
        "secret": lambda: s.open(KEY, seal.Seal(b"guess", b"run-a").seal(KEY, 5, _frame(5))),  # a forger
        "truncated": lambda: s.open(KEY, env[:-1]),
        "empty": lambda: s.open(KEY, b""),
        "plain": lambda: s.open(KEY, _frame(5)),  # an unsealed frame
        "random": lambda: s.open(KEY, b"DS" + bytes(rnd.randrange(256) for _ in range(200))),
    }
    with pytest.raises(ProtocolError):
        cases[what]()


def test_without_a_secret_corruption_and_other_runs_are_still_caught():
    s = seal.Seal(b"", b"run-a")
    assert not s.authenticated
    env = s.seal(KEY, 1, fc.encode_command(Command(3, 1, (0.0, 0.0))))
    with pytest.raises(ProtocolError):
        seal.Seal(b"", b"run-b").open(KEY, env)
    bad = bytearray(env)
    bad[-1] ^= 0x40
    with pytest.raises(ProtocolError):
        s.open(KEY, bytes(bad))


def test_secret_parsing():
    raw = seal.new_secret()
    assert seal.parse_secret(raw.hex() + "\n") == raw
    assert seal.parse_secret("correct horse") == b"correct horse"
    assert len(seal.parse_secret("x" * 200)) == 32
    with pytest.raises(ValueError):
        seal.parse_secret("  \n")
