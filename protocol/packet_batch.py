"""A tick's radio packets of many robots as arrays: PacketBatch.

A batch of robots (protocol/batches.py) carries its radio packets by row: a CommandBatch's
`tx` (what each robot sends) and a FrameBatch's `rx` (what each receives). As Packet
objects, a thousand-robot tick makes and reads a few hundred small objects on each side of
the in-process radio; as arrays, the batched firmware writes its answers and requests
straight from its kernels' output, the world's radio gates and counts them with array
operations (world/radio.py `send_batch`), and the firmware's radio kernel reads them
where they lie (agent/radio_intake.py).

Rules:
1. Packet k is row row[k]'s, from src[k] to dst[k], with the payload
   data[off[k]:off[k] + size[k]]: the naive protocol's exact bytes, so its size is what the
   bandwidth figures count. Rows ascend; a row's packets are consecutive, in their order.
2. A PacketBatch is a Mapping row -> tuple[Packet, ...] (the rows with packets): the dict a
   batch would otherwise hold, with the Packets made when asked for. Code that reads
   packets one by one (the frames of one robot, the Zenoh codecs) reads it as ever, and
   `PacketBatch.of(mapping)` turns such a dict into arrays.
3. A value made for one tick, as the batches: nobody mutates one after building it.
4. `of` and `join` start every payload, and every part, at a 4-byte boundary of `data`: the
   naive protocol's messages are whole u32 words, which the firmware's radio kernel reads in
   place (agent/radio_intake.py), so one ragged payload does not shift the others off it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from .frames import Packet

_EMPTY_I = np.zeros(0, np.int64)


def is_run(rows: np.ndarray) -> bool:
    """Whether ascending, distinct `rows` are one run lo, lo+1, ..., hi (a host's robots, mostly):
    a take of them is a slice."""
    return bool(len(rows)) and int(rows[-1]) - int(rows[0]) + 1 == len(rows)


class PacketBatch(Mapping[int, tuple[Packet, ...]]):
    """Packets by row, as arrays (rules 1-3)."""

    __slots__ = ("_span", "data", "dst", "off", "row", "size", "src")

    def __init__(self, row: np.ndarray, src: np.ndarray, dst: np.ndarray, off: np.ndarray, size: np.ndarray,
                 data: bytes) -> None:
        self.row, self.src, self.dst, self.off, self.size, self.data = row, src, dst, off, size, data
        self._span: dict[int, tuple[int, int]] | None = None
        """Row -> (first, end) of its packets, made on first use."""

    @classmethod
    def empty(cls) -> PacketBatch:
        """No packets (one shared instance: a batch is never changed once made)."""
        return _NO_PACKETS

    @classmethod
    def of(cls, packets: Mapping[int, Sequence[Packet]]) -> PacketBatch:
        """The arrays of a by-row dict of Packets (itself, if it is one already)."""
        if isinstance(packets, PacketBatch):
            return packets
        if not packets:
            return cls.empty()
        flat = [(r, pk) for r in sorted(packets) for pk in packets[r]]
        m = len(flat)
        payloads = [bytes(pk.payload) for _, pk in flat]
        size = np.fromiter(map(len, payloads), np.int64, m)
        off = np.zeros(m, np.int64)
        np.cumsum((size[:-1] + 3) & ~3, out=off[1:])  # each payload at a 4-byte boundary (rule 4)
        return cls(np.fromiter((r for r, _ in flat), np.int64, m), np.fromiter((pk.src for _, pk in flat), np.int64, m),
                   np.fromiter((pk.dst for _, pk in flat), np.int64, m), off, size,
                   b"".join(p + bytes(-len(p) % 4) for p in payloads))

    def __len__(self) -> int:
        return len(self.spans())

    def __bool__(self) -> bool:  # any packet (a row with packets): without making the spans
        return len(self.row) > 0

    def __iter__(self) -> Iterator[int]:
        return iter(self.spans())

    def __contains__(self, row: object) -> bool:
        return row in self.spans()

    def __getitem__(self, row: int) -> tuple[Packet, ...]:
        a, b = self.spans()[row]  # KeyError for a row without packets, as the dict
        return self.packets(a, b)

    def __repr__(self) -> str:
        return f"PacketBatch({self.n_packets} packets of {len(self)} rows)"

    @property
    def n_packets(self) -> int:
        return len(self.row)

    def spans(self) -> dict[int, tuple[int, int]]:
        """Row -> (first, end): its packets are first..end-1."""
        if self._span is None:
            row = self.row
            if not len(row):
                self._span = {}
            else:
                cut = np.flatnonzero(row[1:] != row[:-1]) + 1
                starts = np.concatenate(([0], cut)).tolist()
                ends = np.concatenate((cut, [len(row)])).tolist()
                self._span = dict(zip(row[starts].tolist(), zip(starts, ends)))
        return self._span

    def packets(self, a: int = 0, b: int | None = None) -> tuple[Packet, ...]:
        """Packets a..b-1 as Packet objects."""
        b = self.n_packets if b is None else b
        data = self.data
        return tuple(Packet(s, d, data[o:o + z]) for s, d, o, z in
                     zip(self.src[a:b].tolist(), self.dst[a:b].tolist(), self.off[a:b].tolist(), self.size[a:b].tolist()))

    def select(self, k: np.ndarray, row: np.ndarray | None = None) -> PacketBatch:
        """The packets k (in that order), with the rows `row` (default: their own); the caller
        keeps rule 1's order."""
        return PacketBatch(self.row[k] if row is None else row, self.src[k], self.dst[k], self.off[k], self.size[k],
                           self.data)

    def moved(self, by: int) -> PacketBatch:
        """The same packets with every row moved by `by` (a part of a longer batch)."""
        return self if by == 0 else PacketBatch(self.row + by, self.src, self.dst, self.off, self.size, self.data)

    def take(self, rows: np.ndarray) -> PacketBatch:
        """The packets of the rows `rows` (ascending) only, keyed by their positions in it."""
        if is_run(rows):
            lo, hi = np.searchsorted(self.row, (rows[0], rows[-1] + 1)).tolist()
            return PacketBatch(self.row[lo:hi] - rows[0], self.src[lo:hi], self.dst[lo:hi], self.off[lo:hi],
                               self.size[lo:hi], self.data)
        at = np.full(int(self.row.max()) + 1 if self.n_packets else 0, -1, np.int64)
        keep_rows = rows[rows < len(at)]
        at[keep_rows] = np.flatnonzero(rows < len(at))
        new = at[self.row] if self.n_packets else _EMPTY_I
        k = np.flatnonzero(new >= 0)
        return self.select(k, new[k])

    @staticmethod
    def join(parts: Sequence[PacketBatch]) -> PacketBatch:
        """One batch of parts laid end to end, sorted by row (stable: within a row, the parts'
        order, then each part's)."""
        parts = [p for p in parts if p.n_packets]
        if not parts:
            return PacketBatch.empty()
        if len(parts) == 1:
            return parts[0]
        datas = [p.data + bytes(-len(p.data) % 4) for p in parts]  # each part at a 4-byte boundary (rule 4)
        base = np.cumsum([0] + [len(d) for d in datas[:-1]])
        row = np.concatenate([p.row for p in parts])
        order = np.argsort(row, kind="stable")
        cat = np.concatenate
        return PacketBatch(row[order], cat([p.src for p in parts])[order], cat([p.dst for p in parts])[order],
                           cat([p.off + b for p, b in zip(parts, base.tolist())])[order],
                           cat([p.size for p in parts])[order], b"".join(datas))


_NO_PACKETS = PacketBatch(_EMPTY_I, _EMPTY_I, _EMPTY_I, _EMPTY_I, _EMPTY_I, b"")
"""PacketBatch.empty() (rule 3: shared, never changed)."""
