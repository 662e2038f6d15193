"""Adversary firmware (agent/adversaries.py): what each kind sends, that it otherwise behaves as
the honest robot, and what it does to a small swarm with and without the defence."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from dsa.agent.adversaries import (
    ADVERSARIES,
    SPOOF_LAMBDA,
    Noisy,
    Replay,
    Spoof,
    make_firmware,
    parse_adversary,
)
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol import wire
from dsa.protocol.errors import SettingsError
from dsa.protocol.wire import INVALID_FLAG, MessageType
from dsa.runners.loopback import Loopback

POS = {0: (0.0, 0.0), 1: (0.4, 0.0), 2: (0.0, 0.4), 3: (0.4, 0.4)}
SEES = {i: tuple(j for j in POS if j != i) for i in POS}  # a clique: everybody sees everybody
LIAR = 3


def _swarm(kind: str | None, defence: str = "none", seed: int = 1) -> Loopback:
    lb = Loopback(POS, SEES, FirmwareParams(n_robots=4, defence=defence), seed=seed)
    if kind:
        lb.fw[LIAR] = make_firmware(LIAR, seed, lb.params, kind)
    return lb


def _responses(cmd) -> list[tuple[int, tuple]]:
    out = []
    for pkt in cmd.tx:
        if wire.peek_type(pkt.payload) is MessageType.GBP_RESPONSE:
            _, dst, _, _, flat = wire.decode_response_flat(pkt.payload)
            out.append((dst, flat))
    return out


def _items(flat):
    return [(flat[k], flat[k + 1], flat[k + 2], flat[k + 3]) for k in range(0, len(flat), 4)
            if not flat[k] & INVALID_FLAG]


def test_parse_names_kinds_and_arguments():
    assert parse_adversary("3:spoof:0.5") == (3, "spoof:0.5")
    assert parse_adversary("0:silent") == (0, "silent")
    assert set(ADVERSARIES) == {"spoof", "replay", "silent", "noisy"}
    for bad in ("x:spoof", "3", "3:bogus", "3:silent:1", "3:spoof:-1", "3:spoof:abc", "-1:spoof"):
        with pytest.raises(SettingsError):
            parse_adversary(bad)
    assert type(make_firmware(0, 1, FirmwareParams())) is Firmware
    assert make_firmware(0, 1, FirmwareParams(), "spoof:2").arg == 2.0


@pytest.mark.parametrize("kind", ["spoof", "replay", "silent", "noisy"])
def test_an_adversary_moves_and_asks_exactly_like_the_honest_robot(kind):
    honest, adv = _swarm(None), _swarm(kind)
    for _ in range(240):
        honest.step()
        adv.step()
        h, a = honest.last[LIAR], adv.last[LIAR]
        assert a.cmd_vel == h.cmd_vel
        def req(c):
            return [p.payload for p in c.tx if wire.peek_type(p.payload) is MessageType.GBP_REQUEST]

        assert req(a) == req(h)


def test_spoof_answers_offset_beliefs_at_very_high_precision():
    pairs = []

    class Recording(Spoof):
        def forge(self, pkt, kind, t):
            out = super().forge(pkt, kind, t)
            if kind is MessageType.GBP_RESPONSE:
                pairs.append((pkt.payload, out.payload))
            return out

    lb = _swarm(None)
    lb.fw[LIAR] = Recording(LIAR, 1, lb.params, 1.5)
    lb.run(4.0)
    seen = 0
    for honest, forged in pairs:
        h, f = wire.decode_response_flat(honest), wire.decode_response_flat(forged)
        assert h[:4] == f[:4]  # same header: src, dst, seq, number of beliefs
        for (ts_h, ex, ey, lam), (ts_a, sx, sy, slam) in zip(_items(h[4]), _items(f[4])):
            assert ts_a == ts_h and slam == pytest.approx(SPOOF_LAMBDA)
            assert sx / slam == pytest.approx(ex / lam + 1.5, abs=1e-5)
            assert sy / slam == pytest.approx(ey / lam, abs=1e-5)
            seen += 1
    assert seen > 20


def test_silent_never_answers_but_asks():
    lb = _swarm("silent")
    asked = 0
    for _ in range(240):
        lb.step()
        kinds = [wire.peek_type(p.payload) for p in lb.last[LIAR].tx]
        assert MessageType.GBP_RESPONSE not in kinds and MessageType.KNOWLEDGE_RESPONSE not in kinds
        asked += kinds.count(MessageType.GBP_REQUEST)
    assert asked >= 15  # one request per t_message (0.1 s) over 4 s, give or take
    assert lb.fw[LIAR].forged > 0


def test_replay_sends_only_responses_at_least_its_delay_old():
    sent: list[tuple[float, int, bytes]] = []

    class Recording(Replay):
        def forge(self, pkt, kind, t):
            if kind is MessageType.GBP_RESPONSE:
                sent.append((t, pkt.dst, pkt.payload))
            return super().forge(pkt, kind, t)

    lb = _swarm(None)
    lb.fw[LIAR] = Recording(LIAR, 1, lb.params, 1.0)
    replayed = 0
    for k in range(360):
        lb.step()
        t = k / 60
        for pkt in lb.last[LIAR].tx:
            if wire.peek_type(pkt.payload) is MessageType.GBP_RESPONSE:
                olds = [ts for ts, dst, payload in sent if dst == pkt.dst and payload == pkt.payload]
                assert olds and min(olds) <= t - 1.0
                replayed += 1
    assert replayed > 10


def test_noisy_moves_means_keeps_precision():
    shifts = []

    class Recording(Noisy):
        def forge(self, pkt, kind, t):
            out = super().forge(pkt, kind, t)
            if kind is MessageType.GBP_RESPONSE:
                a = _items(wire.decode_response_flat(pkt.payload)[4])
                b = _items(wire.decode_response_flat(out.payload)[4])
                for (_, ex, ey, lam), (_, nx, ny, nlam) in zip(a, b):
                    assert nlam == lam
                    shifts.append((nx / nlam - ex / lam, ny / nlam - ey / lam))
            return out

    lb = _swarm(None)
    lb.fw[LIAR] = Recording(LIAR, 1, lb.params, 0.5)
    lb.run(6.0)
    s = np.array(shifts)
    assert len(s) > 50
    assert np.all(np.abs(s.mean(axis=0)) < 0.2) and np.all(np.abs(s.std(axis=0) - 0.5) < 0.15)


def _origin(lb: Loopback, ids) -> np.ndarray:
    return np.mean([np.subtract(POS[i], lb.last[i].telemetry.p_robot) for i in ids], axis=0)


def test_a_spoofer_drags_the_frame_the_defence_names_it_and_holds_the_frame():
    """Undefended, the Pied Piper leads the frame away further at every exchange. With the
    defence, what the robots accepted before they could tell (first contact: their own beliefs
    are a metre wide, so the lie is consistent with them) stays, but the drag stops once the
    liar is named, and nobody is suspected when nobody lies."""
    honest_ids = [0, 1, 2]
    ref = {d: _swarm(None, d) for d in ("none", "robust")}
    att = {d: _swarm("spoof", d) for d in ("none", "robust")}
    drag: dict[str, list[float]] = {"none": [], "robust": []}
    for k in range(1, 20 * 60 + 1):
        for lb in (*ref.values(), *att.values()):
            lb.step()
        if k in (3 * 60, 20 * 60):
            for d, lb in ref.items():
                drag[d].append(float(np.hypot(*(_origin(att[d], honest_ids) - _origin(lb, honest_ids)))))
    assert drag["none"][1] > drag["none"][0] + 1.0
    assert drag["robust"][1] < 1.0 and abs(drag["robust"][1] - drag["robust"][0]) < 0.01
    for i in honest_ids:
        assert dict(att["robust"].last[i].telemetry.suspicion).get(LIAR, 0.0) >= 1.0
        assert all(s < 1.0 for peer, s in att["robust"].last[i].telemetry.suspicion if peer != LIAR)
        assert ref["robust"].last[i].telemetry.suspicion == ()  # nobody lies: nobody is suspected
    # the honest robots agree among themselves
    o = [np.subtract(POS[i], att["robust"].last[i].telemetry.p_robot) for i in honest_ids]
    assert max(np.hypot(*(a - b)) for a in o for b in o) < 0.05


def test_adversary_runs_are_deterministic_and_settings_carry_them():
    from dsa.settings import RunSettings, make_settings

    s = make_settings(duration=1.0, robots=4, adversary=["1:noisy:0.3", "2:replay"], defence="robust")
    assert s.world.adversaries == ((1, "noisy:0.3"), (2, "replay"))
    assert s.header()["adversaries"] == ["1:noisy:0.3", "2:replay"] and s.header()["defence"] == "robust"
    assert RunSettings.from_dict(s.to_dict()) == s
    with pytest.raises(SettingsError):
        make_settings(robots=4, adversary=["4:spoof"])
    a, b = _swarm("noisy"), _swarm("noisy")
    a.run(3.0)
    b.run(3.0)
    assert msgspec.msgpack.encode(a.last[LIAR]) == msgspec.msgpack.encode(b.last[LIAR])  # byte for byte
