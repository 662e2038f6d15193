"""The ether: range-gated, counted delivery of radio packets; the paper's perfect radio, or a
radio that drops, delays, duplicates and caps (RadioParams, world/world_params.py).

Rules (the perfect radio, `Radio`; `ModelRadio` keeps 2-5 and changes 1 as its rule 6 says):
1. A packet in robot i's Command.tx at tick k is delivered in the TickFrame of tick k+1 to
   its destination only, and only if at tick k (send time) the destination is alive, is not
   i, and is in range: centre distance <= r_sense + body radius, the sensing rule.
2. The radio sets Packet.src to the sending robot's id; a sender's claim is never trusted.
3. Delivery order is deterministic: by sender id, then by order in the sender's tx.
4. The radio does not decode. Each packet is typed for accounting by protocol.wire.peek_type;
   one that fails it is typed "malformed" and still delivered (the receiver counts and drops).
5. Accounting, in payload bytes and packets, per robot and per type:
   sent (every packet in tx, dropped or not), delivered (charged to the receiver), dropped
   (charged to the sender). A packet in flight to a robot that dies before its frame is built
   is moved from delivered to dropped. Every drop is also counted by cause (DROP_CAUSES).
6. ModelRadio, per packet in this order: the sender's budget (token bucket; a packet that
   does not fit is not sent: cause "budget") -> the range gate at send time ("range",
   "dead") -> the channel: independent loss, the link's Gilbert-Elliott state, the range
   edge ("loss", "burst", "edge") -> a delay of 1 + round((latency + jitter * U) * hz) ticks,
   plus the hold-back of a reordered packet -> perhaps a duplicate with its own delay. A
   packet is counted as delivered when it is queued (as rule 5), so a packet still in flight
   at the end of a run is delivered and also reported in flight. Random numbers come from
   the radio's own Generator (SeedSequence(seed, spawn_key=(RADIO_STREAM,))), drawn only
   for the features in use, in send order; the perfect radio draws none.
7. A Gilbert-Elliott link is a pair of robots (both directions share the channel). Its
   two-state Markov chain steps every tick but is evaluated lazily, when a packet uses the
   link: P(bad after k ticks) = pi + (s - pi) (1 - p_gb - p_bg)^k, exactly, one draw. A
   link's first use draws its state from the stationary distribution (P(bad) = pi), so every
   link is bad pi of its time however short its life. Per packet, pi is the loss only of
   packets sent at times independent of the link's state: an answer goes back a tick after
   its request got through, and finds the link bad with p_gb only, so a run's
   channel_loss_fraction is below pi (docs/decisions.md#d53); stats() gives it per type.
8. `send_batch` takes a batch's packets as arrays (protocol/packet_batch.py, from the
   batched firmware in-process) with rules 1-5 applied by array operations: the same gate,
   counts and delivery order as `send` packet by packet (tests/test_packet_batch.py), and
   the next tick's packets as one PacketBatch by destination. A radio that defines its own
   `send` (ModelRadio, a plugin) is given them sender by sender as Packets.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.frames import Packet
from dsa.protocol.packet_batch import PacketBatch
from dsa.protocol.plugins import Registry
from dsa.protocol.wire import HEADER_SIZE, MessageType, ProtocolError, peek_type
from dsa.world.neighbours import Links
from dsa.world.world_params import RadioParams, WorldParams

TYPE_NAMES: tuple[str, ...] = ("gbp_request", "gbp_response", "knowledge_request", "knowledge_response", "malformed")
"""Accounting columns; index = MessageType value - 1, malformed last."""
MALFORMED = len(TYPE_NAMES) - 1
_N_TYPES = len(TYPE_NAMES)
assert [m.value for m in MessageType] == list(range(1, MALFORMED + 1))

DROP_CAUSES: tuple[str, ...] = ("range", "dead", "budget", "loss", "burst", "edge")
"""Why a packet was dropped: out of range or no such robot, destination dead (at send time
or before delivery), over the sender's budget, and the three channel losses."""
_RANGE, _DEAD, _BUDGET, _LOSS, _BURST, _EDGE = range(len(DROP_CAUSES))
CHANNEL_CAUSES = ("loss", "burst", "edge")
RADIO_STREAM = 3
"""spawn_key of the radio's SeedSequence child: the world's other streams are children 0-2."""


def type_index(payload: bytes) -> int:
    """Accounting column of a payload: its wire message type, or MALFORMED."""
    try:
        return int(peek_type(payload)) - 1
    except ProtocolError:
        return MALFORMED


_COLUMN_OF: dict[int, int] = {first: type_index(bytes([first]) + bytes(HEADER_SIZE - 1)) for first in range(256)}
"""First byte of a payload of at least HEADER_SIZE bytes -> type_index of it: peek_type reads
nothing else, so the radio's per-packet accounting is one dict read (the same column)."""


_COLUMN_TABLE = np.array([_COLUMN_OF[first] for first in range(256)], np.int64)
"""_COLUMN_OF as an array, for a batch of packets' first bytes."""


def _has(link: Links | np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """link[src[k], dst[k]] for every k: the Links' own search, or an (n, n) bool matrix's entries."""
    if type(link) is Links:
        return link.has(src, dst)
    return np.asarray(link, bool)[src, dst]


def _columns(pb: PacketBatch) -> np.ndarray:
    """type_index of every payload of pb, by its first byte (as _column)."""
    if not pb.n_packets:
        return np.zeros(0, np.int64)
    u8 = np.frombuffer(pb.data, np.uint8) if pb.data else np.zeros(1, np.uint8)
    first = u8[np.minimum(pb.off, len(u8) - 1)]
    return np.where(pb.size >= HEADER_SIZE, _COLUMN_TABLE[first], MALFORMED)


def _linked(link: Links | np.ndarray, src: int) -> list[int]:
    """The robots src can reach this tick, ascending: Links' own list, or from an (n, n) bool
    matrix's row (tests and tools may gate with a matrix)."""
    if type(link) is Links:
        return link.linked(src)
    return np.flatnonzero(np.asarray(link[src])).tolist()


def _column(payload: bytes) -> int:
    """type_index(payload) by the table above."""
    return _COLUMN_OF[payload[0]] if len(payload) >= HEADER_SIZE else MALFORMED


class Radio:
    """Gates, queues and counts packets for n robots."""

    def __init__(self, n: int) -> None:
        self.n = n

        def z() -> np.ndarray:
            return np.zeros((n, _N_TYPES), np.int64)

        self.sent_bytes, self.sent_packets = z(), z()
        self.delivered_bytes, self.delivered_packets = z(), z()  # charged to the receiver
        self.dropped_bytes, self.dropped_packets = z(), z()  # charged to the sender
        self._queued: list[list[tuple[Packet, int]]] = [[] for _ in range(n)]  # for next tick
        self._inbox: list[list[tuple[Packet, int]]] = [[] for _ in range(n)]  # for this tick
        self._queued_batches: list[PacketBatch] = []  # send_batch's, keyed by destination, for next tick
        self._inbox_batches: list[PacketBatch] = []  # for this tick
        self.cause_packets = [0] * len(DROP_CAUSES)
        self.cause_bytes = [0] * len(DROP_CAUSES)
        self.duplicated_packets = 0
        self.model = "perfect"

    def begin(self, tick: int, pos_c: np.ndarray) -> None:
        """Start of tick `tick`'s sends, with robot centres pos_c (n,) complex [m]. The perfect
        radio needs neither (World.step calls this only for a ModelRadio)."""

    def _drop(self, src: int, k: int, size: int, cause: int) -> None:
        self.dropped_bytes[src][k] += size
        self.dropped_packets[src][k] += 1
        self.cause_bytes[cause] += size
        self.cause_packets[cause] += 1

    def send(self, src: int, tx: tuple[Packet, ...], link: Links, alive: list[bool]) -> None:
        """Gate, count and queue robot src's packets of this tick (link, alive at send time)."""
        n, column_of = self.n, _COLUMN_OF
        sent_b, sent_p = self.sent_bytes[src], self.sent_packets[src]
        row = _linked(link, src)
        for pkt in tx:
            payload = pkt.payload
            if type(payload) is not bytes:
                payload = bytes(payload)
            size = len(payload)
            k = column_of[payload[0]] if size >= HEADER_SIZE else MALFORMED  # _column, inlined
            sent_b[k] += size
            sent_p[k] += 1
            dst = pkt.dst
            if isinstance(dst, int) and 0 <= dst < n and alive[dst] and dst in row:
                if pkt.src != src or payload is not pkt.payload:
                    pkt = Packet(src, dst, payload)  # rule 2 (a Packet that says so already stays itself)
                self._queued[dst].append((pkt, k))
                self.delivered_bytes[dst][k] += size
                self.delivered_packets[dst][k] += 1
            else:
                self._drop(src, k, size, _DEAD if isinstance(dst, int) and 0 <= dst < n and not alive[dst] else _RANGE)

    def send_batch(self, src: np.ndarray, pb: PacketBatch, link: Links, alive: np.ndarray) -> None:
        """`send` for every packet of pb, packet k sent by the live robot src[k] (src ascending,
        each robot's packets in its order: rule 3), with array operations: the same gate, the
        same counts, the same delivery order. A radio of its own (ModelRadio, a plugin) gets
        its `send` called for each sender, with Packets."""
        if type(self).send is not Radio.send:
            al = alive.tolist()
            for a, b in pb.spans().values():
                self.send(int(src[a]), pb.packets(a, b), link, al)
            return
        if not pb.n_packets:
            return
        n, size, dst = self.n, pb.size, pb.dst
        k = _columns(pb)
        np.add.at(self.sent_bytes, (src, k), size)
        np.add.at(self.sent_packets, (src, k), 1)
        valid = (dst >= 0) & (dst < n)
        d = np.where(valid, dst, 0)
        ok = valid & alive[d] & _has(link, src, d)  # no robot is linked to itself
        if not ok.all():
            bad = np.flatnonzero(~ok)
            cause = np.where(valid[bad] & ~alive[d[bad]], _DEAD, _RANGE)
            self._drop_many(src[bad], k[bad], size[bad], cause)
        go = np.flatnonzero(ok)
        if len(go):
            np.add.at(self.delivered_bytes, (dst[go], k[go]), size[go])
            np.add.at(self.delivered_packets, (dst[go], k[go]), 1)
            go = go[np.argsort(dst[go], kind="stable")]  # by destination, each in send order
            self._queued_batches.append(PacketBatch(dst[go], src[go], dst[go], pb.off[go], size[go], pb.data))

    def _drop_many(self, src: np.ndarray, k: np.ndarray, size: np.ndarray, cause: np.ndarray) -> None:
        np.add.at(self.dropped_bytes, (src, k), size)
        np.add.at(self.dropped_packets, (src, k), 1)
        by_cause_b = np.bincount(cause, weights=size, minlength=len(DROP_CAUSES))
        by_cause_p = np.bincount(cause, minlength=len(DROP_CAUSES))
        for c in np.flatnonzero(by_cause_p).tolist():
            self.cause_bytes[c] += int(by_cause_b[c])
            self.cause_packets[c] += int(by_cause_p[c])

    def advance(self) -> None:
        """End of tick: packets queued now become the next tick's inbox."""
        old = self._inbox  # whatever was not taken was delivered to a frame nobody built
        self._inbox = self._queued
        for box in old:
            if box:
                box.clear()
        self._queued = old
        self._inbox_batches, self._queued_batches = self._queued_batches, []

    def _unbatch(self) -> None:
        """The inbox's batches as per-robot boxes, merged by sender (rule 3): for a tick whose
        packets came both ways, or a reader of one robot's packets."""
        if not self._inbox_batches:
            return
        pb = PacketBatch.join(self._inbox_batches)
        self._inbox_batches = []
        mixed = set()
        cols = _columns(pb).tolist()
        for dst, (a, b) in pb.spans().items():
            box = self._inbox[dst]
            if box:
                mixed.add(dst)
            box.extend(zip(pb.packets(a, b), cols[a:b]))
        for dst in mixed:
            self._inbox[dst].sort(key=lambda e: e[0].src)  # stable: each sender's packets in its order

    def take(self, dst: int) -> tuple[Packet, ...]:
        """This tick's packets for dst (consumes them: they are now delivered)."""
        self._unbatch()
        box = self._inbox[dst]
        if not box:
            return ()
        out = tuple(pk for pk, _ in box)
        box.clear()
        return out

    def take_all(self, dsts: list[int]) -> Mapping[int, tuple[Packet, ...]]:
        """take() for each of dsts: robot -> its packets, for those with any; a PacketBatch
        keyed by robot when they all came from send_batch (the in-process batched runner)."""
        inbox = self._inbox
        if self._inbox_batches:
            if not any(inbox):
                pb = PacketBatch.join(self._inbox_batches)
                self._inbox_batches = []
                if len(dsts) == self.n or not pb.n_packets:
                    return pb
                return pb.select(np.flatnonzero(np.isin(pb.row, np.asarray(dsts, np.int64))))
            self._unbatch()
        out = {}
        for d in dsts:
            box = inbox[d]
            if box:
                out[d] = tuple(pk for pk, _ in box)
                box.clear()
        return out

    def kill(self, dst: int) -> None:
        """dst died: its undelivered packets become drops of their senders."""
        for batches in (self._inbox_batches, self._queued_batches):
            for j, pb in enumerate(batches):
                hit = pb.row == dst
                if hit.any():
                    gone = pb.select(np.flatnonzero(hit))
                    cols = _columns(gone)
                    np.add.at(self.delivered_bytes, (gone.dst, cols), -gone.size)
                    np.add.at(self.delivered_packets, (gone.dst, cols), -1)
                    self._drop_many(gone.src, cols, gone.size, np.full(gone.n_packets, _DEAD))
                    batches[j] = pb.select(np.flatnonzero(~hit))
        for box in (self._inbox[dst], self._queued[dst]):
            for pkt, k in box:
                size = len(pkt.payload)
                self.delivered_bytes[dst][k] -= size
                self.delivered_packets[dst][k] -= 1
                self._drop(pkt.src, k, size, _DEAD)
            box.clear()

    # --- totals ---------------------------------------------------------------------

    def totals(self) -> dict[str, np.ndarray]:
        """(n, types) int64 arrays: sent/delivered/dropped bytes and packets."""
        return {name: np.array(getattr(self, name), dtype=np.int64).reshape(self.n, _N_TYPES)
                for name in ("sent_bytes", "sent_packets", "delivered_bytes", "delivered_packets",
                             "dropped_bytes", "dropped_packets")}

    def delivered_by_type(self) -> list[int]:
        """Total delivered payload bytes per type (cheap; for the time series)."""
        return self.delivered_bytes.sum(axis=0).tolist()

    def in_flight(self) -> int:
        """Packets queued (counted as delivered) that no frame has carried yet."""
        return (sum(len(box) for box in self._queued) + sum(len(box) for box in self._inbox)
                + sum(pb.n_packets for pb in self._queued_batches + self._inbox_batches))

    def link_counts(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(attempts, lost): (n, n) packets from i to j that passed the range gate, and those
        the channel lost; None for the perfect radio, which loses none."""
        return None

    def stats(self) -> dict:
        """JSON-able radio counters for results (world/metrics.py)."""
        channel = sum(self.cause_packets[DROP_CAUSES.index(c)] for c in CHANNEL_CAUSES)
        counts = self.link_counts()
        attempts = int(counts[0].sum()) if counts is not None else None
        return {
            "model": self.model,
            "dropped_packets_by_cause": dict(zip(DROP_CAUSES, self.cause_packets)),
            "dropped_bytes_by_cause": dict(zip(DROP_CAUSES, self.cause_bytes)),
            "duplicated_packets": self.duplicated_packets,
            "in_flight_packets": self.in_flight(),
            "channel_loss_fraction": channel / attempts if attempts else 0.0,
        }


class RadioFactory(Protocol):
    """The radio-model contract: what a ``dsa.radio_models`` entry point names.

    ``factory(params, seed)`` builds the radio of one run from the WorldParams (its settings
    in ``params.radio``, a RadioParams; ``params.n_robots``, ``params.physics_hz``,
    ``params.r_link``) and the run seed. The radio it returns is a :class:`Radio` (subclass
    Radio or ModelRadio and keep rules 1-5: the world calls begin, send, advance, take and
    kill, and reads the counters), with ``model`` set to its name. Its randomness comes
    only from a Generator it makes from ``seed`` (ModelRadio's stream: SeedSequence(seed,
    spawn_key=(RADIO_STREAM,))); no I/O, no clock: the world's tick is its time. It is
    chosen with ``--radio-model NAME`` (RadioParams.model); the other --radio-* settings
    are its to read or to refuse with a SettingsError.
    """

    def __call__(self, p: WorldParams, seed: int) -> Radio: ...


def perfect_radio(p: WorldParams, seed: int) -> Radio:
    """'perfect': the paper's radio (rules 1-5); it takes none of the lossy settings."""
    if p.radio.changed().keys() - {"model"}:
        raise SettingsError(f"the perfect radio takes no radio settings, not {', '.join(sorted(p.radio.changed()))}: "
                            "leave out --radio-model perfect or the --radio-* settings")
    return Radio(p.n_robots)


def model_radio(p: WorldParams, seed: int) -> Radio:
    """'model': loss, bursts, range edge, delay, duplication and a send budget (rule 6)."""
    return ModelRadio(p.n_robots, p.radio, p.physics_hz, p.r_link, seed)


def _check_factory(obj: Any) -> str | None:
    return None if callable(obj) else "is not a radio model: it must be a callable (params, seed) -> Radio"


RADIO_MODELS: Registry[RadioFactory] = Registry("radio_model", _check_factory)
"""Radio models by name: the ``dsa.radio_models`` entry points (perfect, model and every
installed plugin's)."""


def make_radio(p: WorldParams, seed: int) -> Radio:
    """The radio p.radio.model names; without one, the paper's perfect radio for the default
    settings, else the ModelRadio."""
    name = p.radio.model or ("perfect" if p.radio.perfect else "model")
    factory = RADIO_MODELS.load(name)
    try:
        radio = factory(p, seed)
    except (SettingsError, PluginError):  # settings it refuses (one line), or a plugin of its failed
        raise
    except Exception as exc:  # a plugin's failure is named in one line
        raise PluginError(RADIO_MODELS.label(name), f"raised {type(exc).__name__} when built: {exc}") from exc
    if not isinstance(radio, Radio):
        raise PluginError(RADIO_MODELS.label(name), f"built a {type(radio).__name__}, not a dsa.world.radio.Radio")
    return radio


class ModelRadio(Radio):
    """Loss, bursts, range edge, latency, jitter, reordering, duplication, send budget (rule 6)."""

    def __init__(self, n: int, rp: RadioParams, physics_hz: float, r_link: float, seed: int) -> None:
        super().__init__(n)
        self.model = "model"
        self.rp = rp
        self.hz = physics_hz
        self.rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(RADIO_STREAM,)))
        self._tick = 0
        self._pos: np.ndarray | None = None
        self._pending: dict[int, list[list[tuple[Packet, int]]]] = {}
        """due tick -> per-destination packets; the current tick's inbox is self._inbox."""
        self.attempts = np.zeros((n, n), dtype=np.int64)
        self.lost = np.zeros((n, n), dtype=np.int64)
        self.type_attempts = [0] * _N_TYPES
        self.type_lost = [0] * _N_TYPES
        """Packets per type (TYPE_NAMES) that passed the range gate, and those the channel lost."""
        # Gilbert-Elliott, per unordered pair (index [min, max]); state -1 = not used yet
        self._ge = rp.burst_fraction > 0
        if self._ge:
            p_bg = 1.0 / (rp.burst_s * physics_hz)
            f = rp.burst_fraction
            p_gb = p_bg * f / (1.0 - f)
            if p_bg > 1.0 or p_gb > 1.0:
                raise SettingsError(
                    f"radio burst_s {rp.burst_s:g} s is too short for burst_fraction {f:g} at {physics_hz:g} Hz: "
                    f"use burst_s >= {max(1.0, f / (1.0 - f)) / physics_hz:.3g}")
            self._pi = f
            self._lam = 1.0 - p_gb - p_bg
            self._ge_state = np.full((n, n), -1, dtype=np.int8)
            self._ge_tick = np.zeros((n, n), dtype=np.int64)
        self._edge_from = r_link - rp.edge_width
        self._r_link = r_link
        self._budget = rp.budget_bps > 0
        if self._budget:
            self._depth = rp.budget_bps * rp.budget_burst_s
            self._tokens = [self._depth] * n
            self._token_tick = [0] * n
        self._jitter = rp.jitter_s * physics_hz
        self._latency = rp.latency_s * physics_hz
        self._reorder_ticks = round(rp.reorder_s * physics_hz)

    def begin(self, tick: int, pos_c: np.ndarray) -> None:
        if tick != self._tick:
            raise ValueError(f"radio at tick {self._tick}, world at {tick}")
        self._pos = pos_c

    def link_counts(self) -> tuple[np.ndarray, np.ndarray]:
        return self.attempts, self.lost

    def _delay(self) -> int:
        rp, rng = self.rp, self.rng
        x = self._latency
        if self._jitter > 0:
            x += self._jitter * rng.random()
        d = 1 + round(x)
        if rp.reorder > 0 and rng.random() < rp.reorder:
            d += self._reorder_ticks
        return d

    def _channel_lost(self, src: int, dst: int) -> int:
        """The cause that loses this packet on the channel, or -1 (rule 6's order)."""
        rp, rng = self.rp, self.rng
        if rp.loss > 0 and rng.random() < rp.loss:
            return _LOSS
        if self._ge:
            a, b = (src, dst) if src < dst else (dst, src)
            s = self._ge_state[a, b]
            k = self._tick - self._ge_tick[a, b]
            p_bad = self._pi if s < 0 else self._pi + (s - self._pi) * self._lam ** k
            bad = rng.random() < p_bad
            self._ge_state[a, b] = 1 if bad else 0
            self._ge_tick[a, b] = self._tick
            if bad and (rp.burst_loss >= 1.0 or rng.random() < rp.burst_loss):
                return _BURST
        if rp.edge_loss > 0:
            assert self._pos is not None  # begin() set it for this tick
            d = abs(self._pos[dst] - self._pos[src])
            if d > self._edge_from:
                p = rp.edge_loss * min(1.0, (d - self._edge_from) / (self._r_link - self._edge_from))
                if rng.random() < p:
                    return _EDGE
        return -1

    def _queue(self, pkt: Packet, k: int, delay: int) -> None:
        due = self._tick + delay
        boxes = self._pending.get(due)
        if boxes is None:
            boxes = self._pending[due] = [[] for _ in range(self.n)]
        boxes[pkt.dst].append((pkt, k))
        size = len(pkt.payload)
        self.delivered_bytes[pkt.dst][k] += size
        self.delivered_packets[pkt.dst][k] += 1

    def send(self, src: int, tx: tuple[Packet, ...], link: Links, alive: list[bool]) -> None:
        n = self.n
        sent_b, sent_p = self.sent_bytes[src], self.sent_packets[src]
        row = _linked(link, src)
        rp = self.rp
        for pkt in tx:
            payload = pkt.payload
            if type(payload) is not bytes:
                payload = bytes(payload)
            size = len(payload)
            k = _column(payload)
            sent_b[k] += size
            sent_p[k] += 1
            if self._budget:
                last = self._token_tick[src]
                if last != self._tick:
                    refill = rp.budget_bps * (self._tick - last) / self.hz
                    self._tokens[src] = min(self._depth, self._tokens[src] + refill)
                    self._token_tick[src] = self._tick
                if size > self._tokens[src]:
                    self._drop(src, k, size, _BUDGET)
                    continue
                self._tokens[src] -= size
            dst = pkt.dst
            if not (isinstance(dst, int) and 0 <= dst < n and alive[dst] and dst in row):
                self._drop(src, k, size, _DEAD if isinstance(dst, int) and 0 <= dst < n and not alive[dst] else _RANGE)
                continue
            self.attempts[src, dst] += 1
            self.type_attempts[k] += 1
            cause = self._channel_lost(src, dst)
            if cause >= 0:
                self.lost[src, dst] += 1
                self.type_lost[k] += 1
                self._drop(src, k, size, cause)
                continue
            out = Packet(src, dst, payload)
            self._queue(out, k, self._delay())
            if rp.duplicate > 0 and self.rng.random() < rp.duplicate:
                self.duplicated_packets += 1
                self._queue(out, k, self._delay())

    def stats(self) -> dict:
        """Radio.stats(), and with Gilbert-Elliott bursts channel_loss_fraction_by_type: the
        channel's loss per message type (None for a type never sent), which bursts split
        unevenly between requests and answers (rule 7). Only then: the results of the other
        models stay as they were, key for key."""
        out = super().stats()
        if self._ge:
            out["channel_loss_fraction_by_type"] = {name: (lost / tried if tried else None) for name, tried, lost
                                                    in zip(TYPE_NAMES, self.type_attempts, self.type_lost)}
        return out

    def advance(self) -> None:
        for box in self._inbox:  # whatever was not taken was delivered to a frame nobody built
            if box:
                box.clear()
        self._tick += 1
        boxes = self._pending.pop(self._tick, None)
        self._inbox = boxes if boxes is not None else [[] for _ in range(self.n)]

    def kill(self, dst: int) -> None:
        boxes = [self._inbox[dst]] + [b[dst] for b in self._pending.values()]
        for box in boxes:
            for pkt, k in box:
                size = len(pkt.payload)
                self.delivered_bytes[dst][k] -= size
                self.delivered_packets[dst][k] -= 1
                self._drop(pkt.src, k, size, _DEAD)
            box.clear()

    def in_flight(self) -> int:
        return sum(len(box) for boxes in self._pending.values() for box in boxes) + \
            sum(len(box) for box in self._inbox)
