"""A tick's radio packets for the robots of a Swarm, answered and applied in one kernel call.

Each robot's `Firmware._receive` takes its packets one by one: a few Python calls and one
kernel call per packet, most of the batched step's time at hundreds of robots. Here the
packets of every robot that received any are laid end to end as the wire's u32 words
(every message of the naive protocol is a whole number of words), and
agent/exchange_kernels.intake answers the GBP requests and applies the GBP responses that the
wire and the firmware would accept, in each robot's arrival order. What it leaves (knowledge
messages, anything malformed, a graph that must grow first) goes to the robot's own
`_receive`, from that packet on, in order: so every count, error and answer is the one
`Firmware.step` makes (tests/test_swarm.py, tests/test_swarm_behaviours.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dsa.protocol.frames import Packet

from . import exchange_kernels as X
from . import graph_kernels as K
from .firmware import Firmware
from .graph_arrays import GraphBatch

_WORD = np.dtype("<u4")
_EMPTY = b""


def intake(bt: GraphBatch, rx: Mapping[int, Sequence[Packet]], rl: list[int], fws: list[Firmware],
           eager: bool) -> tuple[dict[int, list[Packet]], set[int]]:
    """The packets sent in answer, by index of the tick's batch (the rows with packets in),
    and the indices whose `_receive` took a packet (only it counts protocol errors); `rl`
    maps an index to its row of `bt`, `fws` to its Firmware."""
    tx: dict[int, list[Packet]] = {}
    received: set[int] = set()
    order: list[tuple[int, Packet]] = []
    for i, pkts in rx.items():
        tx[i] = []
        order += [(i, pkt) for pkt in pkts]
    n = len(order)
    if not n:
        return tx, received
    chunks = []
    for i, pkt in order:  # a payload that is not whole words, or not for this robot, goes to its _receive
        p = pkt.payload
        ok = type(p) is bytes and not len(p) & 3 and pkt.dst == fws[i].id
        chunks.append(p if ok else _EMPTY)
    lens = np.fromiter(map(len, chunks), np.int64, n) >> 2
    start = np.zeros(n + 1, np.int64)
    np.cumsum(lens, out=start[1:])
    words = np.frombuffer(_EMPTY.join(chunks), _WORD)
    rows = np.fromiter((rl[i] for i, _ in order), np.int64, n)
    bt.ensure_suspects(rows, max(map(len, rx.values())))  # a response per packet, each may test a new peer
    me = np.fromiter((fws[i].id for i, _ in order), np.int64, n)
    src = np.fromiter((pkt.src for _, pkt in order), np.int64, n)
    out = np.empty(int((lens + 4 * bt.st[rows, K.NFAC] + 3).sum()), _WORD)  # room for every answer
    out_start = np.empty(n + 1, np.int64)
    status = np.empty(n, np.int64)
    X.intake(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_peer, bt.rem_msg, bt.prm64,
             bt.prm32, bt.sus_score, bt.sus_tests, rows, me, src, words, start, bool(eager), out, out_start, status)
    answers = out[:out_start[n]].tobytes()
    for (i, pkt), s, a, b in zip(order, status.tolist(), out_start[:n].tolist(), out_start[1:].tolist()):
        if s == X.ANSWERED:
            tx[i].append(Packet(fws[i].id, pkt.src, answers[4 * a:4 * b]))
        elif s == X.SLOW:
            fws[i]._receive(pkt, tx[i])
            received.add(i)
    return tx, received
