"""The defence (agent/robust.py): bounded precision, Huber factors and messages, the detector;
off by default, so the paper's graph is untouched.

These run on the firmware's own graph (agent/graph_arrays.RowGraph with the defence set),
through the calls the firmware makes: a response's belief for our outward factor, a
response's message for our variable, a firing. tests/test_graph_arrays.py shows the same
graph equals the reference RobustGraph (tests/reference/robust_graph.py) bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from dsa.agent import gaussian as G
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.graph_arrays import RowGraph
from dsa.agent.robust import OPS_ROBUST_FACTOR
from dsa.protocol.errors import SettingsError

ROBUST = FirmwareParams(defence="robust", sigma_prior=0.05)
"""The defence, and an anchor of sigma 0.05 m: our own information about x_0."""
LAM_OBS = 1.0 / 0.02**2
PEER = 7


def _graph(judging: bool = True, params: FirmwareParams = ROBUST) -> tuple[RowGraph, int]:
    """Our variable x_0 at (0, 0), sigma 0.05 m, with an outward factor to robot 7 at z = (0.3, 0)."""
    g = RowGraph.alone(params)
    g.add_first_variable(0)
    k = g.add_observation(PEER, (0.3, 0.0))
    g.judging = judging
    return g, k


def _belief(g: RowGraph, mean_x: float, sigma: float) -> None:
    """The peer's answer carries its belief of x_0: mean (mean_x, 0), sigma."""
    e0, e1, lam = G.from_moments(mean_x, 0.0, sigma)
    g.apply_flat(PEER, 1, (0, float(e0), float(e1), float(lam)), False)


def _message(g: RowGraph, mean_x: float, sigma: float) -> None:
    """The peer's answer carries its factor's message to our x_0: mean (mean_x, 0), sigma."""
    e0, e1, lam = G.from_moments(mean_x, 0.0, sigma)
    g.apply_flat(PEER, 0, (0, float(e0), float(e1), float(lam)), False)


def _factor(g: RowGraph, k: int) -> dict:
    return g.export()["factors"][k]


def _remote(g: RowGraph) -> dict:
    """Robot 7's messages into x_0, as {peer: (eta_x, eta_y, lam)}."""
    return {m["robot"]: (*m["eta"], m["lam"]) for m in g.export()["variables"][0]["remote_messages"]}


def test_the_paper_graph_unless_the_defence_is_set():
    assert not RowGraph.alone(FirmwareParams()).batch.robust
    assert RowGraph.alone(ROBUST).batch.robust
    assert Firmware(0, 1).graph.batch.robust is False  # type: ignore[union-attr]
    with pytest.raises(SettingsError):
        FirmwareParams(defence="maybe")
    with pytest.raises(SettingsError):
        FirmwareParams(defence="robust", suspicion_alarm=0.0)


def test_a_message_more_precise_than_an_observation_is_dropped_and_names_its_sender_at_once():
    g, _ = _graph(judging=False)  # proof counts even before the robot judges its peers
    _message(g, 0.01, 0.001)  # sigma 1 mm: no honest factor sends that
    assert PEER not in _remote(g) and g.named(PEER)
    g2, _ = _graph(judging=False)
    _message(g2, 0.01, 0.03)  # possible: kept, not named
    assert PEER in _remote(g2) and not g2.named(PEER)
    assert _remote(g2)[PEER][2] == pytest.approx(1 / 0.03**2, rel=1e-6)


def test_remote_beliefs_are_bounded():
    """A belief claimed at sigma 0.1 mm counts as sigma_remote_min = 1 cm: our factor's message
    has alpha * lam_cap, the mean unchanged (mu_b - z)."""
    g, k = _graph()
    _belief(g, 0.3, 0.0001)
    g.fire_at(k)
    lam_cap = 1 / 0.01**2
    m = _factor(g, k)["msg_a"]
    assert m["lam"] == pytest.approx(LAM_OBS * lam_cap / (LAM_OBS + lam_cap), rel=1e-5)
    assert m["eta"][0] / m["lam"] == pytest.approx(0.0, abs=1e-5)
    p, kp = _graph(params=FirmwareParams(sigma_prior=0.05))  # the paper's graph takes it at face value
    _belief(p, 0.3, 0.0001)
    p.fire_at(kp)
    assert _factor(p, kp)["msg_a"]["lam"] == pytest.approx(LAM_OBS, rel=1e-4)


def test_huber_scales_an_inconsistent_factor_by_k_over_d():
    g, k = _graph()
    _belief(g, 0.3 + 0.5, 0.05)  # 0.5 m further than z says
    sigma_f = _factor(g, k)["sigma"]
    flops = g.flops
    g.fire_at(k)
    var = 1 / LAM_OBS + 0.05**2 + 0.05**2
    w = 3.0 / (0.5 / np.sqrt(var))
    lam_b = 1 / 0.05**2
    expect = (w * LAM_OBS) * lam_b / (w * LAM_OBS + lam_b)  # alpha * lam_p with the scaled lam_f
    m = _factor(g, k)["msg_a"]
    assert m["lam"] == pytest.approx(expect, rel=1e-4)
    assert m["eta"][0] / m["lam"] == pytest.approx(0.5, abs=1e-5)  # mean mu_b - z, unchanged
    assert _factor(g, k)["sigma"] == sigma_f  # the factor's own precision is not changed
    assert g.flops - flops >= OPS_ROBUST_FACTOR
    # a consistent factor fires as the paper's would
    g2, k2 = _graph()
    p2, kp = _graph(params=FirmwareParams(sigma_prior=0.05))
    for x in (g2, p2):
        _belief(x, 0.31, 0.05)
    g2.fire_at(k2)
    p2.fire_at(kp)
    for key in ("msg_a", "remote_computed"):
        assert _factor(g2, k2)[key] == _factor(p2, kp)[key]


def test_huber_scales_an_inconsistent_message():
    """A remote message 0.5 m from our belief is kept with its precision scaled by k / d."""
    g, _ = _graph()
    _message(g, 0.5, 0.03)
    d = 0.5 / np.sqrt(0.03**2 + 0.05**2)
    assert _remote(g)[PEER][2] == pytest.approx((3.0 / d) / 0.03**2, rel=1e-4)
    assert _remote(g)[PEER][0] / _remote(g)[PEER][2] == pytest.approx(0.5, abs=1e-5)


def test_detector_names_a_persistent_liar_clears_a_peer_that_turns_consistent():
    g, k = _graph(judging=False)
    _belief(g, 1.3, 0.05)  # 1 m off: d^2 ~ 190
    for _ in range(10):
        g.fire_at(k)
    assert not g.suspects  # not judging yet (before the proxy convergence): no score
    g.judging = True
    for _ in range(ROBUST.suspicion_min_tests):
        assert not g.named(PEER)
        g.fire_at(k)
    assert g.named(PEER) and _factor(g, k)["msg_a"] is None  # named: its factor's message leaves our belief
    assert g.suspicion_report() == ((PEER, pytest.approx(1 / ROBUST.suspicion_alarm)),)
    _belief(g, 0.3, 0.05)  # consistent from now on
    for _ in range(ROBUST.suspicion_memory):
        g.fire_at(k)
    assert not g.named(PEER) and _factor(g, k)["msg_a"] is not None
    assert g.suspects[PEER][1] == ROBUST.suspicion_min_tests + ROBUST.suspicion_memory


def test_a_peer_with_a_large_id_is_judged_too():
    """The detector keeps a slot per peer tested, whatever its id (ids are u16)."""
    p = FirmwareParams(defence="robust", sigma_prior=0.05, n_robots=3)
    g = RowGraph.alone(p)
    g.add_first_variable(0)
    e0, e1, lam = G.from_moments(0.01, 0.0, 0.001)
    g.apply_flat(900, 0, (0, float(e0), float(e1), float(lam)), False)
    assert g.named(900) and not g.named(2) and not g.named(5000)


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
