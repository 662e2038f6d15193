"""DSA-KE's carrier knowledge: one (Gaussian position, t_observed) per carrier (paper, Methods).

Positions are in the robot's own swarm frame, so they are only as good as its shared
reference frame. More recent observations always win, even with a larger variance, because
the carrier may have moved since the older one.
"""

from __future__ import annotations

from dataclasses import dataclass

from dsa.protocol.frames import CarrierEstimate
from dsa.protocol.wire import KnowledgeEntry

NEVER = 0.0
"""t_observed of a carrier never seen (the paper's t = 0)."""
_MIN_T = 1e-3
"""Observations at t = 0 are stored at 1 ms so that they do not read as 'never'."""


@dataclass(slots=True)
class CarrierKnowledge:
    mean: tuple[float, float]
    """Carrier position [m; own swarm frame]."""
    variance: float
    """sigma_position^2 + the observer's own position variance [m^2]."""
    t_observed: float
    """Shared-clock time of the observation [s]."""


class KnowledgeTable:
    def __init__(self, n_carriers: int) -> None:
        self.entries: list[CarrierKnowledge | None] = [None] * n_carriers
        """Replaced, never mutated: observe and merge are the only writers (they drop the caches)."""
        # estimates() and oldest() are read every tick (telemetry, DSA-KE), and a sighting
        # changes one entry: so each CarrierEstimate is built once per change of its entry,
        # and the tuple and the oldest are recomputed only after a change.
        self._est: list[CarrierEstimate | None] = [None] * n_carriers
        self._estimates: tuple[CarrierEstimate, ...] | None = ()
        self._oldest: int | None = None
        self._oldest_fresh = False

    def __len__(self) -> int:
        return len(self.entries)

    def observe(self, carrier: int, mean: tuple[float, float], variance: float, t: float) -> bool:
        """Record a sighting; False if the id is outside the table (an unknown carrier)."""
        if not 0 <= carrier < len(self.entries):
            return False
        self.entries[carrier] = CarrierKnowledge(mean, variance, max(t, _MIN_T))
        self._changed(carrier)
        return True

    def times(self) -> tuple[float, ...]:
        """What we send on every exchange: t_observed per carrier, 0 for never."""
        return tuple(NEVER if e is None else e.t_observed for e in self.entries)

    def newer_than(self, times: tuple[float, ...]) -> tuple[KnowledgeEntry, ...]:
        """Our entries that are more recent than the requester's (what we reply)."""
        out = []
        for cid, e in enumerate(self.entries):
            theirs = times[cid] if cid < len(times) else NEVER
            if e is not None and e.t_observed > theirs:
                out.append(KnowledgeEntry(cid, e.t_observed, e.mean, e.variance))
        return tuple(out)

    def merge(self, entries: tuple[KnowledgeEntry, ...]) -> int:
        """Replace only older entries; returns how many were replaced."""
        n = 0
        for k in entries:
            if not 0 <= k.carrier < len(self.entries):
                continue
            mine = self.entries[k.carrier]
            if mine is None or k.t_observed > mine.t_observed:
                self.entries[k.carrier] = CarrierKnowledge(k.mean, k.variance, k.t_observed)
                self._changed(k.carrier)
                n += 1
        return n

    def _changed(self, carrier: int) -> None:
        self._est[carrier] = None
        self._estimates = None
        self._oldest_fresh = False

    def all_known(self) -> bool:
        return all(e is not None for e in self.entries)

    def oldest(self) -> int | None:
        """The carrier we know least recently about (DSA-KE's target)."""
        if not self._oldest_fresh:
            entries = self.entries
            if not entries or not self.all_known():
                self._oldest = None
            else:
                times = [e.t_observed for e in entries]  # type: ignore[union-attr]  # all_known(): no None
                self._oldest = min(range(len(times)), key=times.__getitem__)
            self._oldest_fresh = True
        return self._oldest

    def estimates(self) -> tuple[CarrierEstimate, ...]:
        if self._estimates is None:
            est = self._est
            for cid, e in enumerate(self.entries):
                if e is not None and est[cid] is None:
                    est[cid] = CarrierEstimate(cid, e.mean, e.variance ** 0.5, e.t_observed)
            self._estimates = tuple([x for x in est if x is not None])
        return self._estimates
