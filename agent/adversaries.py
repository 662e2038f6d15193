"""Adversaries: firmware variants that lie, replay or stay silent, beside the honest Firmware.

Kinds (`--adversary ID:KIND[:ARG]`; ARG in brackets, its default after the colon):
    spoof[:D=1]      answers with its beliefs and its outward messages moved by D metres along
                     x, at precision SPOOF_LAMBDA (sigma 1 mm): a confident false belief, the
                     "Pied Piper" of the authors' fork
    replay[:S=2]     answers each request with the response it sent that requester S seconds
                     ago or more (valid packets, stale content); nothing until it has one
    silent           listens and requests, never answers (no GBP or knowledge responses)
    noisy[:S=1]      answers with every mean moved by N(0, S^2) per axis [m], precision
                     unchanged (plausible garbage)

Rules:
1. An adversary *is* an honest Firmware whose answers are rewritten after Firmware.step, in
   the Command's tx. It senses, moves, estimates and requests exactly as the honest robot
   would (the honest generator draws the same numbers), so the honest Firmware carries no
   adversary code, and in DSA-RW the robots move exactly as in the run without adversaries:
   the frame's drag is the estimate's alone.
2. Its own randomness comes from a separate generator seeded (seed, robot id,
   ADVERSARY_STREAM); like the firmware it is pure (no I/O, no clock), so `dsa sim` and
   `dsa run` stay bit-identical with adversaries.
3. Only GBP responses are forged (the shared frame is the target); silent withholds
   knowledge responses as well. Requests, and the Telemetry the world reads, are honest.
4. Kinds are plugins (protocol/plugins.py, entry-point group ``dsa.adversaries``; the four
   above register in dsa-swarm's pyproject.toml like any other). The contract is
   :class:`Adversary`'s: a subclass whose ``forge`` rewrites packets, pure as the firmware is
   (rule 2). An exception from ``forge`` is a PluginError naming the kind, robot and tick.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar

import msgspec
import numpy as np

from dsa.protocol import wire
from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.frames import Command, Packet, TickFrame
from dsa.protocol.plugins import Registry
from dsa.protocol.wire import INVALID_FLAG, MessageType

from .firmware import Firmware
from .firmware_params import FirmwareParams
from .graph_arrays import RowGraph

ADVERSARY_STREAM = 0xAD
"""Third word of an adversary's own seed, so it never shares the honest generator's stream."""
SPOOF_LAMBDA = 1.0e6
"""Precision of a spoofed belief or message [1/m^2]: sigma 1 mm, 'very high precision'."""


class Adversary(Firmware):
    """An honest Firmware whose GBP responses go through `forge` (rule 1).

    The adversary contract (a ``dsa.adversaries`` entry point names a subclass): ``kind`` is
    its name; ``default_arg`` the default of its number (``ID:KIND:ARG``), or None if it
    takes none; it is built as ``cls(robot_id, seed, params, arg)``. ``forge(pkt, kind, t)``
    sees every GBP and knowledge response the honest firmware sends and returns the packet
    to send instead, or None to send nothing. Its randomness comes from ``adv_rng`` only (the
    honest ``rng`` must draw exactly what it would: rule 1); no I/O, no clock (``t`` is the
    shared time); it must return within the shells' per-step budget (--plugin-timeout).
    """

    kind: ClassVar[str] = ""
    default_arg: ClassVar[float | None] = None

    def __init__(self, robot_id: int, seed: int, params: FirmwareParams | None = None,
                 arg: float | None = None, graph: RowGraph | None = None) -> None:
        super().__init__(robot_id, seed, params, graph)
        self.arg = self.default_arg if arg is None else float(arg)
        self.adv_rng = np.random.default_rng([int(seed), int(robot_id), ADVERSARY_STREAM])
        self.forged = 0
        """Responses rewritten or withheld so far."""

    def step(self, frame: TickFrame) -> Command:
        cmd = super().step(frame)
        if not cmd.tx:
            return cmd
        return msgspec.structs.replace(cmd, tx=tuple(self.forge_tx(cmd.tx, frame.t, frame.tick)))

    def forge_tx(self, tx: Sequence[Packet], t: float, tick: int) -> list[Packet]:
        """The packets to send instead of the honest firmware's `tx` of this tick: its
        responses through `forge` (rule 1). Firmware.step and the batched step (agent/swarm.py)
        both end with it."""
        out_tx: list[Packet] = []
        for pkt in tx:
            kind = wire.peek_type(pkt.payload)
            try:
                out = self.forge(pkt, kind, t) if kind in (MessageType.GBP_RESPONSE,
                                                           MessageType.KNOWLEDGE_RESPONSE) else pkt
            except Exception as exc:  # rule 4: named in one line, the shell stops the run
                raise PluginError(ADVERSARIES.label(self.kind), f"raised {type(exc).__name__}: {exc}", self.id,
                                  tick) from exc
            if out is not pkt:
                self.forged += 1
            if out is not None:
                out_tx.append(out)
        return out_tx

    def forge(self, pkt: Packet, kind: MessageType, t: float) -> Packet | None:
        """The packet to send instead of an honest response (None: send nothing)."""
        return pkt


class _ItemForger(Adversary):
    """Rewrites every valid item (belief or message) of a GBP response by `item`."""

    def forge(self, pkt: Packet, kind: MessageType, t: float) -> Packet | None:
        if kind is not MessageType.GBP_RESPONSE:
            return pkt
        src, dst, seq, n_beliefs, flat = wire.decode_response_flat(pkt.payload)
        out = list(flat)
        for k in range(0, len(out), 4):
            if out[k] & INVALID_FLAG or not out[k + 3] > 0:
                continue
            lam = out[k + 3]
            mx, my, lam = self.item(out[k + 1] / lam, out[k + 2] / lam, lam)
            out[k + 1], out[k + 2], out[k + 3] = lam * mx, lam * my, lam
        return Packet(pkt.src, pkt.dst, wire.encode_response_flat(src, dst, seq, n_beliefs, out))

    def item(self, mx: float, my: float, lam: float) -> tuple[float, float, float]:
        raise NotImplementedError


class Spoof(_ItemForger):
    """A confident false belief: every mean moved by D metres along x, precision SPOOF_LAMBDA."""

    kind = "spoof"
    default_arg = 1.0

    def item(self, mx: float, my: float, lam: float) -> tuple[float, float, float]:
        assert self.arg is not None  # default_arg is a number
        return mx + self.arg, my, SPOOF_LAMBDA


class Noisy(_ItemForger):
    """Random beliefs: every mean moved by N(0, S^2) per axis, precision unchanged."""

    kind = "noisy"
    default_arg = 1.0

    def item(self, mx: float, my: float, lam: float) -> tuple[float, float, float]:
        assert self.arg is not None  # default_arg is a number
        dx, dy = self.adv_rng.normal(0.0, self.arg, 2)
        return mx + float(dx), my + float(dy), lam


class Silent(Adversary):
    """Listens and requests, never answers."""

    kind = "silent"

    def forge(self, pkt: Packet, kind: MessageType, t: float) -> Packet | None:
        return None


class Replay(Adversary):
    """Answers each request with its response to the same requester S seconds ago or more."""

    kind = "replay"
    default_arg = 2.0

    def __init__(self, robot_id: int, seed: int, params: FirmwareParams | None = None,
                 arg: float | None = None, graph: RowGraph | None = None) -> None:
        super().__init__(robot_id, seed, params, arg, graph)
        self._sent: dict[int, deque[tuple[float, bytes]]] = {}

    def forge(self, pkt: Packet, kind: MessageType, t: float) -> Packet | None:
        if kind is not MessageType.GBP_RESPONSE:
            return pkt
        hist = self._sent.setdefault(pkt.dst, deque())
        hist.append((t, pkt.payload))
        old = None
        assert self.arg is not None  # default_arg is a number
        while hist and hist[0][0] <= t - self.arg:
            old = hist.popleft()  # the newest one old enough is the last popped
        if old is None:
            return None
        hist.appendleft(old)  # keep it: it is replayed until a newer one is old enough
        return Packet(pkt.src, pkt.dst, old[1])


def _check_kind(obj: Any) -> str | None:
    if isinstance(obj, type) and issubclass(obj, Adversary):
        return None
    return "is not an adversary: it must be a subclass of dsa.agent.adversaries.Adversary"


ADVERSARIES: Registry[type[Adversary]] = Registry("adversary", _check_kind)
"""Adversary kinds by name (CONTRIBUTING.md section 4.4: registered, listed, an unknown name is
an error): the ``dsa.adversaries`` entry points (rule 4)."""


def parse_kind(kind: str) -> tuple[str, float | None]:
    """'spoof:0.5' -> ('spoof', 0.5); 'silent' -> ('silent', None). SettingsError if unknown."""
    name, _, arg = str(kind).partition(":")
    if name not in ADVERSARIES:
        raise SettingsError(ADVERSARIES.unknown(name))
    if not arg:
        return name, None
    if ADVERSARIES.load(name).default_arg is None:
        raise SettingsError(f"adversary '{name}' takes no argument, not '{arg}'")
    try:
        x = float(arg)
    except ValueError:
        raise SettingsError(f"adversary '{name}': '{arg}' is not a number") from None
    if not (math.isfinite(x) and x >= 0):
        raise SettingsError(f"adversary '{name}': its argument must be a number >= 0, not {arg}")
    return name, x


def parse_adversary(text: str) -> tuple[int, str]:
    """'3:spoof:0.5' (the CLI's ID:KIND[:ARG]) -> (3, 'spoof:0.5')."""
    rid, sep, kind = str(text).partition(":")
    try:
        robot = int(rid)
    except ValueError:
        robot = -1
    if not sep or robot < 0:
        raise SettingsError(f"--adversary wants ID:KIND[:ARG] with a robot id, e.g. 3:spoof:1, not '{text}'")
    parse_kind(kind)
    return robot, kind


def make_firmware(robot_id: int, seed: int, params: FirmwareParams | None = None,
                  adversary: str | None = None, graph: RowGraph | None = None) -> Firmware:
    """The honest Firmware, or the adversary variant named by `adversary` ('spoof:1', ...);
    `graph`: its graph as a row of a batch (agent/swarm.py), else a batch of one."""
    if not adversary:
        return Firmware(robot_id, seed, params, graph)
    name, arg = parse_kind(adversary)
    cls = ADVERSARIES.load(name)
    try:  # the contract's four arguments; a batch's row only for the built-in kinds (agent/swarm.py)
        return cls(robot_id, seed, params, arg) if graph is None else cls(robot_id, seed, params, arg, graph)
    except PluginError as exc:  # its behaviour's
        raise exc.at(robot=robot_id) from exc.__cause__
    except SettingsError:
        raise
    except Exception as exc:  # rule 4
        raise PluginError(ADVERSARIES.label(name), f"raised {type(exc).__name__} when built: {exc}", robot_id) from exc
