"""Radio: range gating at send time, src stamping, order, byte accounting, drops; the radio
models (loss, bursts, range edge, latency, jitter, reordering, duplication, send budget)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol import wire
from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command, Packet
from dsa.world.core import World
from dsa.world.radio import (
    DROP_CAUSES,
    TYPE_NAMES,
    ModelRadio,
    Radio,
    make_radio,
    type_index,
)
from dsa.world.world_params import RadioParams, WorldParams

REQ = wire.encode(wire.GbpRequest(0, 0, 0, (1, 2, 3)))  # 24 bytes
RESP = wire.encode(wire.GbpResponse(0, 0, 0, (wire.WireItem(1, (0.0, 0.0), 1.0),), ()))  # 28 bytes
KREQ = wire.encode(wire.KnowledgeRequest(0, 0, 0, (0.0, 1.0)))  # 20 bytes
KRESP = wire.encode(wire.KnowledgeResponse(0, 0, 0, (wire.KnowledgeEntry(0, 1.0, (0.0, 0.0), 0.1),)))  # 32
BAD = b"\xff" * 15


def test_type_index():
    assert [type_index(x) for x in (REQ, RESP, KREQ, KRESP, BAD, b"", b"\x01")] == [0, 1, 2, 3, 4, 4, 4]
    assert TYPE_NAMES == ("gbp_request", "gbp_response", "knowledge_request", "knowledge_response", "malformed")


def step_all(w: World, tx: dict[int, list[Packet]]) -> None:
    w.frames()
    w.step({i: Command(i, w.tick, (0.0, 0.0), tuple(tx.get(i, ()))) for i in w.alive_ids})


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 40), st.floats(1.5, 6.0), st.integers(0, 2**32 - 1))
def test_gating_delivers_exactly_the_in_range_packets(n, side, seed):
    rng = np.random.default_rng(seed)
    p = WorldParams(n_robots=n, arena=max(side, 7.0))
    w = World(p, seed % 1000)
    pos = rng.uniform(-side / 2 + 0.2, side / 2 - 0.2, (n, 2))  # overlaps allowed: gating only
    w.teleport(pos)
    # every robot sends one packet to every other robot, with a lying src
    tx = {i: [Packet(src=999, dst=j, payload=REQ) for j in range(n) if j != i] for i in range(n)}
    step_all(w, tx)
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    for f in w.frames():
        got = [pk.src for pk in f.rx]
        expect = [i for i in range(n) if i != f.robot_id and d[i, f.robot_id] <= p.r_link]
        assert got == expect  # in range: always delivered; out of range: never; order by sender
        assert all(pk.dst == f.robot_id and pk.payload == REQ for pk in f.rx)
    r = w.results()
    n_in = int(((d <= p.r_link) & ~np.eye(n, dtype=bool)).sum())
    assert r["packets_sent"] == n * (n - 1)
    assert r["packets_delivered"] == n_in
    assert r["packets_dropped"] == n * (n - 1) - n_in


def test_gated_at_send_time_delivered_next_tick_in_tx_order():
    w = World(WorldParams(n_robots=3, arena=6.0), 0)
    w.teleport([[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]])
    w.frames()
    w.step({2: Command(2, 0, (0.0, 0.0), (Packet(2, 0, KREQ), Packet(2, 0, REQ))),
            1: Command(1, 0, (0.0, 0.0), (Packet(7, 0, RESP),))})
    # robot 1 moves out of range before delivery: still delivered (it was in range at send time)
    w.teleport([[0.0, 0.0], [3.0, 0.0], [-0.5, 0.0]])
    f0 = w.frames()[0]
    assert [(pk.src, pk.payload) for pk in f0.rx] == [(1, RESP), (2, KREQ), (2, REQ)]
    assert w.frames()[1].rx == ()
    w.step({})
    assert w.frames()[0].rx == ()  # delivered once only


def test_bytes_counted_equal_payload_lengths_by_type():
    p = WorldParams(n_robots=3, arena=6.0)
    w = World(p, 0)
    w.teleport([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0]])  # 2 is out of everyone's range
    sent = dict.fromkeys(TYPE_NAMES, 0)
    deliv = dict.fromkeys(TYPE_NAMES, 0)
    rng = np.random.default_rng(3)
    kinds = [REQ, RESP, KREQ, KRESP, BAD]
    for _ in range(60):
        tx = {}
        for i in range(3):
            pk = []
            for _ in range(int(rng.integers(0, 4))):
                k = int(rng.integers(5))
                dst = int(rng.integers(0, 4))  # 3 is no robot at all
                pk.append(Packet(i, dst, kinds[k]))
                sent[TYPE_NAMES[k]] += len(kinds[k])
                if {i, dst} == {0, 1}:
                    deliv[TYPE_NAMES[k]] += len(kinds[k])
            tx[i] = pk
        step_all(w, tx)
    r = w.results()
    dur = w.t
    for name in TYPE_NAMES:
        assert r["sent_by_type"][name] * 3 * dur == pytest.approx(sent[name])
        assert r["bandwidth_by_type"][name] * 3 * dur == pytest.approx(deliv[name])
    assert r["bandwidth_bytes_per_s_per_robot"] * 3 * dur == pytest.approx(sum(deliv.values()))
    assert r["bytes_dropped"] == sum(sent.values()) - sum(deliv.values())
    tot = w._radio.totals()
    assert tot["sent_bytes"].sum() == sum(sent.values())


def test_malformed_is_delivered_and_counted():
    w = World(WorldParams(n_robots=2, arena=6.0), 0)
    w.teleport([[0.0, 0.0], [0.3, 0.0]])
    step_all(w, {0: [Packet(0, 1, BAD), Packet(0, 1, b"")]})
    assert [pk.payload for pk in w.frames()[1].rx] == [BAD, b""]
    r = w.results()
    assert r["packets_malformed"] == 2 and r["packets_delivered"] == 2
    assert r["bandwidth_by_type"]["malformed"] == pytest.approx(15 / 2 / w.t)


def test_dead_robots_neither_receive_nor_send():
    w = World(WorldParams(n_robots=3, arena=6.0), 0)
    w.teleport([[0.0, 0.0], [0.3, 0.0], [-0.3, 0.0]])
    w.frames()
    w.step({0: Command(0, 0, (0.0, 0.0), (Packet(0, 1, REQ), Packet(0, 2, REQ)))})
    w.mark_dead(1)  # its packet in flight is a drop, not a delivery
    assert [f.robot_id for f in w.frames()] == [0, 2]
    assert w.frames()[1].rx[0].src == 0
    w.step({0: Command(0, 1, (0.0, 0.0), (Packet(0, 1, REQ),)),
            1: Command(1, 1, (0.5, 0.0), (Packet(1, 0, REQ),))})  # ignored: 1 is dead
    assert w.frames()[0].rx == ()
    r = w.results()
    assert r["packets_sent"] == 3 and r["packets_delivered"] == 1 and r["packets_dropped"] == 2
    assert r["dead"] == [{"id": 1, "tick": 1, "t_s": pytest.approx(1 / 60)}]


def test_radio_unit_counts():
    radio = Radio(2)
    link = np.array([[False, True], [True, False]])
    radio.send(0, (Packet(0, 1, REQ), Packet(0, 0, REQ), Packet(0, -1, RESP)), link, [True, True])
    tot = radio.totals()
    assert tot["sent_bytes"][0].tolist() == [48, 28, 0, 0, 0]
    assert tot["delivered_bytes"][1].tolist() == [24, 0, 0, 0, 0]
    assert tot["dropped_packets"][0].tolist() == [1, 1, 0, 0, 0]
    radio.advance()
    assert radio.take(1) == (Packet(0, 1, REQ),) and radio.take(1) == ()


# --- radio models (RadioParams, ModelRadio) ---------------------------------------------------


HZ = 60.0
R_LINK = WorldParams().r_link


def _req(i: int) -> bytes:
    """A 12-byte GBP request whose seq carries i (so arrivals can be matched to sends)."""
    return wire.encode(wire.GbpRequest(0, 1, i & 0xFFFF, ()))


def _drive(rp: RadioParams, ticks: int, seed: int = 0, distance: float = 0.3, every: int = 1,
           payload=_req) -> tuple[ModelRadio, list[tuple[int, int]]]:
    """Robot 0 sends one packet to robot 1 every `every` ticks; returns (radio, [(sent, received)])."""
    radio = ModelRadio(2, rp, HZ, R_LINK, seed)
    pos_c = np.array([0.0 + 0.0j, distance + 0.0j])
    link = np.array([[False, distance <= R_LINK], [distance <= R_LINK, False]])
    got = []
    for k in range(ticks):
        radio.begin(k, pos_c)
        if k % every == 0:
            radio.send(0, (Packet(0, 1, payload(k)),), link, [True, True])
        radio.advance()
        got += [(wire.decode(pk.payload).seq, k + 1) for pk in radio.take(1)]
    return radio, got


def _identity(radio) -> None:
    tot = radio.totals()
    assert tot["sent_packets"].sum() == (tot["delivered_packets"].sum() + tot["dropped_packets"].sum()
                                         - radio.duplicated_packets)
    assert tot["dropped_packets"].sum() == sum(radio.cause_packets)


def test_the_default_is_the_perfect_radio_and_draws_nothing():
    assert RadioParams().perfect and type(make_radio(WorldParams(), 1)) is Radio
    assert type(World(WorldParams(n_robots=3, arena=6.0), 0)._radio) is Radio
    assert isinstance(make_radio(WorldParams(radio=RadioParams(loss=0.1)), 1), ModelRadio)
    # a deterministic model (latency only) draws nothing either
    radio, got = _drive(RadioParams(latency_s=0.1), 60)
    assert radio.rng.bit_generator.state == ModelRadio(2, RadioParams(), HZ, R_LINK, 0).rng.bit_generator.state
    assert got == [(k, k + 7) for k in range(60 - 6)]  # 1 tick + round(0.1 s * 60 Hz)
    _identity(radio)


def test_independent_loss_rate_and_accounting():
    radio, got = _drive(RadioParams(loss=0.3), 4000)
    lost = 1 - len(got) / 4000
    assert abs(lost - 0.3) < 4 * np.sqrt(0.3 * 0.7 / 4000)
    assert [k for k, _ in got] == sorted(k for k, _ in got) and all(r == k + 1 for k, r in got)
    c = dict(zip(DROP_CAUSES, radio.cause_packets))
    assert c["loss"] == 4000 - len(got) and c["burst"] == c["edge"] == c["budget"] == 0
    assert radio.lost[0, 1] == c["loss"] and radio.attempts[0, 1] == 4000
    s = radio.stats()
    assert s["channel_loss_fraction"] == pytest.approx(lost) and s["model"] == "model"
    assert "channel_loss_fraction_by_type" not in s  # a model without bursts reports what it did before
    _identity(radio)


def _loss_runs(got: list[tuple[int, int]], n: int) -> list[int]:
    lost = np.ones(n, dtype=bool)
    lost[[k for k, _ in got]] = False
    runs, cur = [], 0
    for x in lost:
        if x:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    return runs


def test_gilbert_elliott_has_the_loss_rate_and_burst_length_it_is_set_to():
    n = 30000
    rp = RadioParams(burst_fraction=0.2, burst_s=0.5)  # bad 20 % of the time, for 30 ticks on average
    radio, got = _drive(rp, n, seed=4)
    lost = 1 - len(got) / n
    assert abs(lost - 0.2) < 0.05  # about n / 150 independent bursts
    burst = np.mean(_loss_runs(got, n))
    assert 20 < burst < 45  # geometric with mean 30 ticks
    assert radio.cause_packets[DROP_CAUSES.index("burst")] == n - len(got)
    _, got_iid = _drive(RadioParams(loss=0.2), n, seed=4)
    assert np.mean(_loss_runs(got_iid, n)) < 1.5  # independent loss: runs of 1 / (1 - p) = 1.25
    # sparse use of the link (one packet every 6 ticks) sees the same chain: lazy, exact evaluation
    m = n // 2
    _, sparse = _drive(rp, 6 * m, seed=5, every=6, payload=lambda k: _req(k // 6))
    assert abs(1 - len(sparse) / m - 0.2) < 0.05
    # P(bad at the next packet | bad) = pi + (1 - pi) lam^6 = 0.82: runs of 5.5 packets
    assert 4 < np.mean(_loss_runs(sparse, m)) < 7.5


def _ge_chain(f: float, burst_s: float, hz: float = HZ) -> tuple[float, float]:
    """(p_gb, lam) of the Gilbert-Elliott chain set to bad fraction f, mean bad time burst_s."""
    p_bg = 1.0 / (burst_s * hz)
    p_gb = p_bg * f / (1.0 - f)
    return p_gb, 1.0 - p_gb - p_bg


def _corr_sum(ticks, lam: float) -> float:
    """sum over i, j of lam^|t_i - t_j|: Var(number of bad samples) / (pi (1 - pi)) of one
    stationary chain sampled at these ticks (the chain's autocorrelation at lag d is lam^d)."""
    t = np.asarray(ticks, dtype=float)
    return float((lam ** np.abs(t[:, None] - t[None, :])).sum())


@pytest.mark.parametrize("burst_loss", [1.0, 0.5])
def test_gilbert_elliott_links_are_bad_their_fraction_of_the_time_from_their_first_use(burst_loss):
    """Issue #32 item 6: 2016 links, each used for 0.5 s (shorter than a 1-s burst), half from
    tick 0 and half from tick 600, one packet per link and tick. Each link is bad 20 % of its
    life and loses burst_fraction * burst_loss of its packets, within 4 standard errors from
    the chain's autocorrelation. A chain started in the good state fails both by far: bad
    5 % of the first 30 ticks, the first packets none."""
    n, life, late = 64, 30, 600
    f, q = 0.2, burst_loss
    rp = RadioParams(burst_fraction=f, burst_s=1.0, burst_loss=q)
    radio = ModelRadio(n, rp, HZ, R_LINK, seed=11)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    start = {pr: (0 if (pr[0] + pr[1]) % 2 else late) for pr in pairs}
    link = ~np.eye(n, dtype=bool)
    pos = np.zeros(n, dtype=complex)
    first_lost = 0
    for k in range(late + life):
        radio.begin(k, pos)
        for a in range(n):
            tx = tuple(Packet(a, b, REQ) for b in range(a + 1, n) if start[a, b] <= k < start[a, b] + life)
            if tx:
                radio.send(a, tx, link, [True] * n)
        if k in (0, late):
            first_lost += sum(int(radio.lost[a, b]) for a, b in pairs if start[a, b] == k)
        radio.advance()
    m = len(pairs)
    assert int(radio.attempts.sum()) == m * life
    lost = np.array([radio.lost[a, b] for a, b in pairs], dtype=float)
    loss = lost.sum() / (m * life)
    _, lam = _ge_chain(f, 1.0)
    # Var(lost on a link) = q^2 Var(bad ticks) + q (1 - q) E(bad ticks)
    var_link = q * q * f * (1 - f) * _corr_sum(range(life), lam) + q * (1 - q) * f * life
    se = np.sqrt(m * var_link) / (m * life)
    assert abs(loss - f * q) < 4 * se, (loss, se)
    assert se < 0.012  # the test can tell 20 % from the good-state start's 5 %
    for cohort in (0, late):  # no cohort of links starts good
        sel = np.array([start[pr] == cohort for pr in pairs])
        assert abs(lost[sel].sum() / (sel.sum() * life) - f * q) < 4 * se * np.sqrt(2)
    p1 = f * q  # the first packet of a link: lost with the stationary probability
    assert abs(first_lost / m - p1) < 4 * np.sqrt(p1 * (1 - p1) / m)


def test_a_whole_run_with_bursts_loses_the_bad_fraction_of_requests_and_few_answers():
    """Issue #32 item 6, the whole run (`dsa sim --radio-burst-fraction 0.2 --radio-burst-s 1
    --radio-burst-loss 1`, 10 robots, 4 seeds x 120 s). Requests go out on the firmware's
    schedule, whatever the link's state, and lose the bad-time fraction 0.2; an answer goes
    back one tick after its request arrived, over a link that was good then, and is lost with
    p_gb = 1/240 only. So channel_loss_fraction is the mix, about 0.11, not 0.2: the radio
    delivers its setting, and the exchange's traffic samples it unevenly (docs/decisions.md#d53).
    Tolerances: 4 standard errors, from the chain's autocorrelation at the requests' ticks."""
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    f, burst_s = 0.2, 1.0
    p_gb, lam = _ge_chain(f, burst_s)
    req_ticks: dict[tuple[int, int, int], list[int]] = {}
    tried = np.zeros(len(TYPE_NAMES), dtype=np.int64)
    lost = np.zeros(len(TYPE_NAMES), dtype=np.int64)
    for seed in (1, 2, 3, 4):
        def on_tick(world, commands, seed=seed) -> None:
            for cmd in commands.values():
                for pkt in cmd.tx:
                    if type_index(pkt.payload) == 0:  # gbp_request
                        req_ticks.setdefault((seed, min(pkt.src, pkt.dst), max(pkt.src, pkt.dst)), []).append(world.tick)

        s = make_settings(robots=10, duration=120.0, seed=seed, radio_burst_fraction=f, radio_burst_s=burst_s,
                          radio_burst_loss=1.0)
        res = run_inprocess(s, on_tick=on_tick)
        radio = res.world._radio
        assert isinstance(radio, ModelRadio)
        tried += radio.type_attempts
        lost += radio.type_lost
        stats = res.summary()["radio"]
        assert stats["channel_loss_fraction"] == sum(radio.type_lost) / sum(radio.type_attempts)
        by_type = stats["channel_loss_fraction_by_type"]
        assert by_type["gbp_request"] == radio.type_lost[0] / radio.type_attempts[0]
        assert by_type["knowledge_request"] is None  # no carriers: never sent
    n_req, n_ans = int(tried[0]), int(tried[1])
    assert tried.sum() == tried[:2].sum() and n_req > 10000 and n_ans > 0.7 * n_req
    se_req = np.sqrt(f * (1 - f) * sum(_corr_sum(t, lam) for t in req_ticks.values())) / n_req
    assert se_req < 0.02
    assert abs(lost[0] / n_req - f) < 4 * se_req, (lost[0] / n_req, se_req)
    mu = p_gb * n_ans  # answers: rare, nearly independent losses
    assert abs(lost[1] - mu) < 4 * np.sqrt(mu) + 1, (int(lost[1]), mu)
    total = lost.sum() / tried.sum()
    predicted = (f * n_req + p_gb * n_ans) / (n_req + n_ans)
    tol = 4 * se_req * n_req / (n_req + n_ans) + 4 * np.sqrt(mu) / (n_req + n_ans)
    assert abs(total - predicted) < tol, (total, predicted, tol)
    assert total < f - 2 * tol  # the per-packet loss is not the bad-time fraction


def test_edge_loss_rises_towards_the_range_limit():
    rp = RadioParams(edge_loss=0.8, edge_width=0.1)
    _, inside = _drive(rp, 500, distance=R_LINK - 0.2)
    assert len(inside) == 500
    radio, near = _drive(rp, 4000, distance=R_LINK - 0.01)  # 0.9 of the way up the ramp
    p = 0.8 * 0.9
    assert abs(1 - len(near) / 4000 - p) < 4 * np.sqrt(p * (1 - p) / 4000)
    assert radio.cause_packets[DROP_CAUSES.index("edge")] == 4000 - len(near)
    _, outside = _drive(rp, 100, distance=R_LINK + 0.01)
    assert outside == []


def test_jitter_and_reordering_delay_within_their_bounds_and_let_packets_overtake():
    _, got = _drive(RadioParams(latency_s=0.05, jitter_s=0.1), 3000, seed=2)
    delays = np.array([r - k for k, r in got])
    assert delays.min() >= 1 + 3 and delays.max() <= 1 + 3 + 6 and len(set(delays)) >= 6
    order = [k for k, _ in got]
    assert order != sorted(order)  # jitter reorders packets on one link
    _, got = _drive(RadioParams(reorder=0.5, reorder_s=0.2), 3000, seed=2)
    delays = np.array([r - k for k, r in got])
    assert set(delays.tolist()) == {1, 13}
    assert abs((delays == 13).mean() - 0.5) < 0.05


def test_duplicates_are_delivered_twice_and_counted_once_as_sent():
    radio, got = _drive(RadioParams(duplicate=0.2), 3000, seed=3)
    assert len(got) + radio.in_flight() == 3000 + radio.duplicated_packets
    assert abs(radio.duplicated_packets / 3000 - 0.2) < 0.03
    counts = np.bincount([k for k, _ in got])
    assert counts.max() == 2 and (counts == 2).sum() == radio.duplicated_packets
    assert radio.totals()["sent_packets"].sum() == 3000
    _identity(radio)


def test_send_budget_is_a_token_bucket_and_drops_what_does_not_fit():
    rp = RadioParams(budget_bps=100.0, budget_burst_s=1.0)
    radio, got = _drive(rp, 600, seed=0)  # 12 bytes every tick: 720 B/s offered for 10 s
    accepted = 12 * len(got)
    assert 100 * 10 + 100 - 12 <= accepted <= 100 * 10 + 100 + 12
    assert radio.cause_packets[DROP_CAUSES.index("budget")] == 600 - len(got) - radio.in_flight()
    # within the budget nothing is dropped
    radio, got = _drive(rp, 600, every=60)
    assert len(got) == 10 and sum(radio.cause_packets) == 0
    _identity(radio)


def test_killed_destination_turns_its_packets_in_flight_into_drops():
    radio = ModelRadio(2, RadioParams(latency_s=0.5), HZ, R_LINK, 0)
    link = np.array([[False, True], [True, False]])
    pos = np.array([0j, 0.3 + 0j])
    for k in range(10):
        radio.begin(k, pos)
        radio.send(0, (Packet(0, 1, _req(k)),), link, [True, True])
        radio.advance()
    assert radio.in_flight() == 10 and radio.delivered_packets[1][0] == 10
    radio.kill(1)
    assert radio.in_flight() == 0 and radio.delivered_packets[1][0] == 0
    assert radio.cause_packets[DROP_CAUSES.index("dead")] == 10
    for k in range(10, 60):
        radio.begin(k, pos)
        radio.advance()
        assert radio.take(1) == ()
    _identity(radio)


def test_same_seed_same_radio_other_seed_other_draws():
    rp = RadioParams(loss=0.2, burst_fraction=0.1, jitter_s=0.05, duplicate=0.1)
    assert _drive(rp, 600, seed=7)[1] == _drive(rp, 600, seed=7)[1]
    assert _drive(rp, 600, seed=7)[1] != _drive(rp, 600, seed=8)[1]


def test_impossible_radio_settings_fail_at_start_with_one_line():
    for bad in ({"loss": 1.0}, {"loss": -0.1}, {"duplicate": 1.5}, {"latency_s": -1.0}, {"burst_s": 0.0},
                {"budget_bps": float("nan")}, {"loss": "x"}):
        with pytest.raises(SettingsError):
            RadioParams(**bad)
    with pytest.raises(SettingsError, match="unknown radio setting"):
        WorldParams.from_dict({"radio": {"los": 0.1}})
    with pytest.raises(SettingsError, match="burst_s"):
        World(WorldParams(n_robots=2, arena=6.0, radio=RadioParams(burst_fraction=0.9, burst_s=0.01)), 0)
    with pytest.raises(SettingsError, match="adversary id 5"):
        WorldParams(n_robots=3, adversaries=((5, "spoof"),))
    p = WorldParams.from_dict({"radio": {"loss": 0.25}, "adversaries": [[1, "silent"]]})
    assert WorldParams.from_dict(p.to_dict()) == p and p.radio.changed() == {"loss": 0.25}


def test_world_with_a_lossy_radio_reports_it_in_results():
    p = WorldParams(n_robots=3, arena=6.0, radio=RadioParams(loss=0.5, latency_s=0.05))
    w = World(p, 1)
    w.teleport([[0.0, 0.0], [0.4, 0.0], [3.0, 0.0]])
    for _ in range(200):
        step_all(w, {0: [Packet(0, 1, REQ), Packet(0, 2, REQ)]})
    r = w.results()
    assert r["params"]["radio"]["loss"] == 0.5
    c = r["radio"]["dropped_packets_by_cause"]
    assert c["range"] == 200 and 70 < c["loss"] < 130
    assert r["packets_sent"] == r["packets_delivered"] + r["packets_dropped"]
    assert r["radio"]["in_flight_packets"] >= 1
    st = w.radio_state()
    assert st["link_attempts"][0, 1] == 200 and st["link_lost"][0, 1] == c["loss"]
