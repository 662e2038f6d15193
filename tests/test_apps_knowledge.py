"""DSA-KE: the carrier knowledge table, its exchange over the wire, and the KE controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.agent.behaviours import DsaKE, Senses
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.knowledge import KnowledgeTable
from dsa.protocol import paper, wire
from dsa.protocol.frames import ObjectKind, Packet, Sighting, TickFrame
from dsa.protocol.wire import KnowledgeEntry, KnowledgeRequest, KnowledgeResponse

# --- the table ---------------------------------------------------------------------------


def test_merge_replaces_only_older_entries():
    t = KnowledgeTable(3)
    t.observe(0, (1.0, 1.0), 0.01, 10.0)
    t.observe(1, (2.0, 2.0), 0.01, 20.0)
    n = t.merge((KnowledgeEntry(0, 5.0, (9.0, 9.0), 0.02),     # older: ignored
                 KnowledgeEntry(1, 20.0, (9.0, 9.0), 0.02),    # same age: ignored
                 KnowledgeEntry(2, 1.0, (3.0, 3.0), 0.5),      # unknown to us: taken
                 KnowledgeEntry(7, 99.0, (0.0, 0.0), 0.1)))    # no such carrier: ignored
    assert n == 1
    assert t.entries[0].mean == (1.0, 1.0) and t.entries[1].mean == (2.0, 2.0)
    assert t.entries[2].mean == (3.0, 3.0)
    # newer wins even with a larger variance: the carrier may have moved
    assert t.merge((KnowledgeEntry(0, 11.0, (4.0, 4.0), 9.0),)) == 1
    assert t.entries[0].mean == (4.0, 4.0) and t.entries[0].variance == 9.0


def test_newer_than_sends_only_what_the_requester_lacks():
    t = KnowledgeTable(3)
    t.observe(0, (1.0, 1.0), 0.01, 10.0)
    t.observe(2, (2.0, 2.0), 0.01, 30.0)
    assert t.times() == (10.0, 0.0, 30.0)
    out = t.newer_than((10.0, 50.0, 0.0))
    assert [e.carrier for e in out] == [2]
    assert [e.carrier for e in t.newer_than(())] == [0, 2]  # a short list reads as 'never'


# --- the exchange in the firmware ---------------------------------------------------------


def _frame(tick: int, rx=(), sightings=()) -> TickFrame:
    return TickFrame(0, tick, tick / 60, 1 / 60, (0.0, 0.0), tuple(sightings), tuple(rx))


def _seeded_firmware() -> Firmware:
    fw = Firmware(0, 1, FirmwareParams(n_robots=2, n_carriers=3, behaviour="ke"))
    fw.step(_frame(0, sightings=[Sighting(ObjectKind.CARRIER, 1, (0.3, 0.0))]))
    assert fw.knowledge.entries[1] is not None
    return fw


def _table(fw: Firmware):
    return [None if e is None else (e.mean, e.variance, e.t_observed) for e in fw.knowledge.entries]


def _good_response(t_observed: float, carrier: int = 2) -> bytes:
    return wire.encode(KnowledgeResponse(1, 0, 5, (KnowledgeEntry(carrier, t_observed, (1.0, -1.0), 0.01),)))


@pytest.mark.parametrize("garbage", [
    b"",
    b"\x00" * 5,
    _good_response(3.0)[:-1],                              # truncated
    _good_response(3.0) + b"\x00",                         # trailing byte
    bytes([0xEE]) + _good_response(3.0)[1:],               # unknown type
    _good_response(3.0).replace(np.float32(0.01).tobytes(), np.float32(-0.01).tobytes()),  # variance < 0
    _good_response(3.0).replace(np.float32(1.0).tobytes(), np.float32(np.nan).tobytes()),   # NaN mean
])
def test_malformed_knowledge_response_is_counted_and_changes_nothing(garbage):
    fw = _seeded_firmware()
    before = _table(fw)
    cmd = fw.step(_frame(1, rx=[Packet(1, 0, garbage)]))
    assert cmd.telemetry.protocol_errors == 1
    assert _table(fw) == before


def test_well_formed_knowledge_response_is_merged_and_a_spoofed_one_dropped():
    fw = _seeded_firmware()
    fw.step(_frame(1, rx=[Packet(1, 0, _good_response(0.5))]))
    assert fw.knowledge.entries[2].mean == (1.0, -1.0)
    # a packet whose header claims another sender than the radio saw: counted, dropped
    spoof = wire.encode(KnowledgeResponse(3, 0, 5, (KnowledgeEntry(0, 9.0, (5.0, 5.0), 0.01),)))
    cmd = fw.step(_frame(2, rx=[Packet(1, 0, spoof)]))
    assert cmd.telemetry.protocol_errors == 1 and fw.knowledge.entries[0] is None
    # an older observation of carrier 1 than ours does not replace it
    before = _table(fw)[1]
    fw.step(_frame(3, rx=[Packet(1, 0, _good_response(1e-4, carrier=1))]))
    assert _table(fw)[1] == before


def test_knowledge_request_is_answered_with_newer_entries_only():
    fw = _seeded_firmware()  # knows carrier 1, observed at t = 0 (stored as 1 ms)

    def replies(tick: int, times: tuple[float, ...]) -> list:
        req = Packet(1, 0, wire.encode(KnowledgeRequest(1, 0, 9, times)))
        tx = fw.step(_frame(tick, rx=[req])).tx
        return [wire.decode(p.payload) for p in tx
                if wire.peek_type(p.payload) == wire.MessageType.KNOWLEDGE_RESPONSE]

    out = replies(1, (0.0, 0.0, 0.0))
    assert len(out) == 1 and out[0].dst == 1 and [e.carrier for e in out[0].entries] == [1]
    assert replies(2, (0.0, 5.0, 0.0)) == []  # nothing newer: no (empty) response


# --- the KE controller ----------------------------------------------------------------------


def _senses(table: KnowledgeTable, p_robot=(0.0, 0.0), converged=True, in_view=(), t=100.0) -> Senses:
    return Senses(t, p_robot, converged, (0.0, 0.0), (), frozenset(in_view), table)


def _known_table() -> KnowledgeTable:
    t = KnowledgeTable(3)
    t.observe(0, (3.0, 0.0), 0.01, 50.0)
    t.observe(1, (0.0, -2.0), 0.01, 20.0)   # the oldest
    t.observe(2, (-1.0, 1.0), 0.01, 80.0)
    return t


def test_ke_heads_for_the_oldest_carrier_at_v_fast_once_all_known_and_converged():
    p = FirmwareParams(n_carriers=3, behaviour="ke")
    ke = DsaKE(p, np.random.default_rng(0))
    vx, vy = ke.command(_senses(_known_table(), p_robot=(0.0, 1.0)))
    assert ke.state == "seek"
    assert (vx, vy) == pytest.approx((0.0, -p.v_fast))
    # not converged: random walk, whatever it knows
    vx, vy = ke.command(_senses(_known_table(), converged=False))
    assert ke.state == "walk" and math.hypot(vx, vy) == pytest.approx(p.v_fast)
    # one carrier unknown: random walk
    partial = KnowledgeTable(3)
    partial.observe(0, (3.0, 0.0), 0.01, 50.0)
    ke.command(_senses(partial))
    assert ke.state == "converged"


def test_ke_walks_on_after_finding_its_target_missing_until_knowledge_changes():
    """Regression: a robot that found the oldest carrier gone must not be pulled back to the
    empty spot as soon as it walks 0.1 m away (the swarm used to jam there for good)."""
    p = FirmwareParams(n_carriers=3, behaviour="ke")
    ke = DsaKE(p, np.random.default_rng(0))
    table = _known_table()
    ke.command(_senses(table, p_robot=(0.02, -2.0)))      # at carrier 1's estimate, not in view
    assert ke.state == "search"
    ke.command(_senses(table, p_robot=(1.0, -1.0)))       # walked away: still searching
    assert ke.state == "search"
    table.merge((KnowledgeEntry(1, 90.0, (2.0, -2.0), 0.01),))  # news of carrier 1: it moved
    ke.command(_senses(table, p_robot=(1.0, -1.0)))       # now carrier 0 (t 50) is the oldest
    assert ke.state == "seek"


def test_ke_finds_a_target_missing_from_sensing_range_not_only_on_the_spot():
    """Regression: robots that cannot reach the stale spot (others jam it) must still see that
    the carrier is gone. Seen at v_agg 0.03 m/s, seed 5: 8 of 10 robots pushing at one empty
    point from 134 s to the end, s_error 1.4 m; an estimate within r_sense would be in view."""
    p = FirmwareParams(n_carriers=3, behaviour="ke")
    assert p.ke_verify_range < paper.R_SENSE
    table = _known_table()                                 # carrier 1's estimate at (0, -2)
    ke = DsaKE(p, np.random.default_rng(0))
    ke.command(_senses(table, p_robot=(0.0, -2.0 + p.ke_verify_range + 0.05)))
    assert ke.state == "seek"                              # beyond the range: keep heading there
    ke.command(_senses(table, p_robot=(0.0, -2.0 + p.ke_verify_range - 0.05)))
    assert ke.state == "search"                            # within range, not in view: it moved
    ke2 = DsaKE(p, np.random.default_rng(0))
    ke2.command(_senses(table, p_robot=(0.0, -2.0 + p.ke_verify_range - 0.05), in_view=(1,)))
    assert ke2.state == "seek"                             # in view: it is there
