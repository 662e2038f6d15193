"""The defence (agent/robust.py): bounded precision, Huber factors and messages, the detector;
off by default, so the paper's graph is untouched."""

from __future__ import annotations

import numpy as np
import pytest

from dsa.agent import gaussian as G
from dsa.agent.factor_graph import LocalGraph, ObservationFactor
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.graph_arrays import RowGraph
from dsa.agent.robust import OPS_ROBUST_FACTOR, RobustGraph, make_graph
from dsa.protocol.errors import SettingsError

ROBUST = FirmwareParams(defence="robust")
LAM_OBS = 1.0 / 0.02**2


def _graph(judging: bool = True) -> tuple[RobustGraph, ObservationFactor]:
    """Our variable x_0 at (0, 0), sigma 0.05 m, with an outward factor to robot 7 at z = (0.3, 0)."""
    g = RobustGraph(ROBUST)
    g.add_first_variable(0)
    v = g.newest
    g.factors[0].g = G.from_moments(0.0, 0.0, 0.05)  # the anchor: our own information
    g.update_belief(v)
    f = g.add_observation(7, (0.3, 0.0))
    g.judging = judging
    return g, f


def test_the_paper_graph_unless_the_defence_is_set():
    assert type(make_graph(FirmwareParams())) is RowGraph
    assert type(make_graph(ROBUST)) is RobustGraph
    assert type(Firmware(0, 1).graph) is RowGraph
    with pytest.raises(SettingsError):
        FirmwareParams(defence="maybe")
    with pytest.raises(SettingsError):
        FirmwareParams(defence="robust", suspicion_alarm=0.0)


def test_a_message_more_precise_than_an_observation_is_capped_and_names_its_sender_at_once():
    g, _ = _graph(judging=False)  # proof counts even before the robot judges its peers
    v = g.set_remote_message(0, 7, G.from_moments(0.01, 0.0, 0.001))  # sigma 1 mm: impossible
    assert v is None or 7 not in v.remote  # the message is dropped: its sender is named
    assert g.named(7)
    g2, _ = _graph(judging=False)
    v = g2.set_remote_message(0, 8, G.from_moments(0.01, 0.0, 0.03))  # possible: kept, not named
    assert 8 in v.remote and not g2.named(8)
    assert float(v.remote[8][2]) == pytest.approx(1 / 0.03**2, rel=1e-6)


def test_remote_beliefs_are_bounded():
    g, f = _graph()
    f.remote_belief = G.from_moments(0.3, 0.0, 0.0001)
    inc = g._remote_incoming(f)
    assert float(inc[2]) == pytest.approx(1 / 0.01**2, rel=1e-6)
    assert float(inc[0] / inc[2]) == pytest.approx(0.3, abs=1e-6)  # the mean is kept


def test_huber_scales_an_inconsistent_factor_by_k_over_d():
    g, f = _graph()
    f.remote_belief = G.from_moments(0.3 + 0.5, 0.0, 0.05)  # 0.5 m further than z says
    lam_f = f.lam_f
    flops = g.ops.flops
    g.fire(f)
    var = 1 / LAM_OBS + 0.05**2 + 0.05**2
    d = 0.5 / np.sqrt(var)
    w = 3.0 / d
    lam_b = 1 / 0.05**2
    expect = (w * LAM_OBS) * lam_b / (w * LAM_OBS + lam_b)  # alpha * lam_p with the scaled lam_f
    assert float(f.msg_a[2]) == pytest.approx(expect, rel=1e-4)
    assert float(f.msg_a[0] / f.msg_a[2]) == pytest.approx(0.5, abs=1e-5)  # mean mu_b - z, unchanged
    assert f.lam_f == lam_f  # restored after the firing
    assert g.ops.flops - flops >= OPS_ROBUST_FACTOR
    # a consistent factor fires as the paper's would
    g2, f2 = _graph()
    p2 = LocalGraph(FirmwareParams())
    p2.add_first_variable(0)
    p2.factors[0].g = g2.factors[0].g
    p2.update_belief(p2.newest)
    f3 = p2.add_observation(7, (0.3, 0.0))
    f2.remote_belief = f3.remote_belief = G.from_moments(0.31, 0.0, 0.05)
    g2.fire(f2)
    p2.fire(f3)
    assert f2.msg_a == f3.msg_a and f2.remote_computed == f3.remote_computed


def test_detector_names_a_persistent_liar_clears_a_peer_that_turns_consistent():
    g, f = _graph(judging=False)
    f.remote_belief = G.from_moments(1.3, 0.0, 0.05)  # 1 m off: d^2 ~ 190
    for _ in range(10):
        g.fire(f)
    assert not g.suspects  # not judging yet (before the proxy convergence): no score
    g.judging = True
    for _ in range(ROBUST.suspicion_min_tests):
        assert not g.named(7)
        g.fire(f)
    assert g.named(7) and f.msg_a is None  # named: its factor's message leaves our belief
    assert g.suspicion_report() == ((7, pytest.approx(1 / ROBUST.suspicion_alarm)),)
    f.remote_belief = G.from_moments(0.3, 0.0, 0.05)  # consistent from now on
    for _ in range(ROBUST.suspicion_memory):
        g.fire(f)
    assert not g.named(7) and f.msg_a is not None


def test_an_honest_firmware_reports_no_suspicion_without_the_defence():
    from dsa.runners.loopback import Loopback

    pos = {0: (0.0, 0.0), 1: (0.4, 0.0), 2: (0.2, 0.3)}
    sees = {i: tuple(j for j in pos if j != i) for i in pos}
    for p, want in ((FirmwareParams(n_robots=3), ()), (FirmwareParams(n_robots=3, defence="robust"), ())):
        lb = Loopback(pos, sees, p, seed=2)
        lb.run(10.0)
        assert all(lb.last[i].telemetry.suspicion == want for i in pos)
        o = [np.subtract(pos[i], lb.last[i].telemetry.p_robot) for i in pos]
        assert max(np.hypot(*(a - b)) for a in o for b in o) < 0.03  # and the frame still converges
