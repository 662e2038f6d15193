"""A tick's radio packets for the robots of a Swarm, answered and applied in one kernel call.

Each robot's `Firmware._receive` takes its packets one by one: a few Python calls and one
kernel call per packet, most of the batched step's time at hundreds of robots. Here the
packets of every robot that received any are read as the wire's u32 words where they lie
(the radio's PacketBatch, protocol/packet_batch.py: every message of the naive protocol is
a whole number of words; other Packets are laid end to end first), and
agent/exchange_kernels.intake answers the GBP requests and applies the GBP responses that the
wire and the firmware would accept, in each robot's arrival order. What it leaves (knowledge
messages, anything malformed, a graph that must grow first) goes to the robot's own
`_receive`, from that packet on, in order: so every count, error and answer is the one
`Firmware.step` makes (tests/test_swarm.py, tests/test_swarm_behaviours.py). The answers
come out as a PacketBatch over the kernel's output, for the radio to take as it is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dsa.protocol.frames import Packet
from dsa.protocol.packet_batch import PacketBatch

from . import exchange_kernels as X
from .firmware import Firmware
from .graph_arrays import GraphBatch

_WORD = np.dtype("<u4")
_VALUE = np.dtype("<f4")


def intake(bt: GraphBatch, rx: Mapping[int, Sequence[Packet]], rows: np.ndarray, ids: np.ndarray, rl: list[int],
           fws: list[Firmware], eager: bool) -> tuple[PacketBatch, dict[int, list[Packet]], set[int]]:
    """A tick's packets for the batch's robots: the kernel's answers (a PacketBatch by index
    of the tick's batch), the packets each robot's own `_receive` sent for what the kernel
    left (by index, in order: they follow the kernel's answers), and the indices whose
    `_receive` took a packet (only it counts protocol errors). `rows` and `rl` map an index to
    its row of `bt`, `ids` to its robot id, `fws` to its Firmware. `rx` (index -> packets) may
    be the world's PacketBatch, read where it lies, or any mapping of Packets."""
    loose: dict[int, list[Packet]] = {}
    received: set[int] = set()
    if not rx:
        return PacketBatch.empty(), loose, received
    given: list[Packet] | None = None  # the Packets themselves, when rx holds Packets
    if isinstance(rx, PacketBatch):
        pb = rx
    else:
        given = [pk for i in sorted(rx) for pk in rx[i]]
        pb = PacketBatch.of({i: [pk if type(pk.payload) is bytes else Packet(pk.src, pk.dst, b"") for pk in rx[i]]
                             for i in sorted(rx)})  # a payload that is not bytes: its _receive judges it
    n = pb.n_packets
    if not n:
        return PacketBatch.empty(), loose, received
    at = pb.row
    if bt.robust:  # a response per packet, each may test a new peer
        bt.ensure_suspects(rows[at], int(np.bincount(at).max()))
    data = pb.data + bytes(-len(pb.data) % 4)
    words = np.frombuffer(data, _WORD)
    a_at, a_src, a_dst, a_off, a_size, out, slow = X.intake(
        bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_peer, bt.rem_msg, bt.prm64, bt.prm32,
        bt.sus_score, bt.sus_tests, rows, ids, at, pb.src, pb.dst, pb.off, pb.size, words,
        words.view(_VALUE), bool(eager))
    answers = PacketBatch(a_at, a_src, a_dst, a_off, a_size, out.tobytes())
    if len(slow):
        for k, pkt in zip(slow.tolist(), pb.select(slow).packets() if given is None else [given[k] for k in slow.tolist()]):
            i = int(at[k])
            fws[i]._receive(pkt, loose.setdefault(i, []))
            received.add(i)
    return answers, loose, received
