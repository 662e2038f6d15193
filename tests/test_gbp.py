"""GBP on the firmware: closed-form messages, agreement with a centralised solver, the window."""

from __future__ import annotations

import numpy as np
import pytest

from dsa.agent import gaussian as G
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol import paper
from dsa.runners.loopback import Loopback
from tests.reference.factor_graph import (
    LocalGraph,
    ObservationFactor,
    OdometryFactor,
    PriorFactor,
    Variable,
)


def test_between_factor_messages_are_the_exact_marginal_both_ways():
    """m_{f->b}(x_b) = int f(x_a, x_b) m_a(x_a) dx_a = N(mu_a + z, 1/lam_a + 1/lam_f); and back."""
    z, sigma_f = (0.3, -0.7), 0.05
    f = OdometryFactor(Variable(0), Variable(1), z, sigma_f)
    mu_a, sig_a = np.array([1.25, 2.5]), 0.2
    to_b = G.as_array(f.to_b(G.from_moments(*mu_a, sig_a)))
    var_b = sig_a**2 + sigma_f**2
    np.testing.assert_allclose(to_b[2], 1 / var_b, rtol=1e-6)
    np.testing.assert_allclose(to_b[:2] / to_b[2], mu_a + z, rtol=1e-6)

    mu_b, sig_b = np.array([-0.5, 4.0]), 0.1
    to_a = G.as_array(f.to_a(G.from_moments(*mu_b, sig_b)))
    np.testing.assert_allclose(to_a[2], 1 / (sig_b**2 + sigma_f**2), rtol=1e-6)
    np.testing.assert_allclose(to_a[:2] / to_a[2], mu_b - np.array(z), rtol=1e-6)
    assert to_a.dtype == np.float32 and to_b.dtype == np.float32


def test_gaussians_are_float32_scalars_and_round_like_an_fpu():
    """Every component stays np.float32 through the GBP operations, and a sum rounds per step as
    a float32 FPU does, not once at the end as float64 would."""
    f = OdometryFactor(Variable(0), Variable(1), (0.1, 0.2), 0.05)
    g = G.from_moments(0.3, -0.7, 0.2)
    for m in (g, f.to_a(g), f.to_b(g), G.add(g, g), G.sub(g, G.from_moments(0.0, 0.0, 1.0))):
        assert len(m) == 3 and all(type(x) is np.float32 for x in m)
    big, tiny = G.from_info(1.0, 0.0, 1.0), G.from_info(2.0**-25, 0.0, 1.0)
    assert G.add(G.add(big, tiny), tiny)[0] == np.float32(1.0)  # each 1 + 2^-25 rounds back to 1
    assert 1.0 + 2.0**-25 + 2.0**-25 != 1.0


def test_first_message_undamped_then_damped():
    p = FirmwareParams()
    g = LocalGraph(p)
    g.add_first_variable(0)
    b = g.add_variable(1, (0.5, 0.0), 0.05)
    odo = next(f for f in g.factors if isinstance(f, OdometryFactor))
    first = G.as_array(odo.msg_b)
    np.testing.assert_allclose(first[:2] / first[2], [0.5, 0.0], atol=1e-6)  # prior mean 0 + z
    # change the source belief, fire: the new message is 0.2 * computed + 0.8 * previous
    g.variables[0].belief = G.from_moments(1.0, 0.0, 1.0)
    g.fire(odo)
    assert g.ops.damping_ops > 0
    assert not np.allclose(G.as_array(odo.msg_b), first)
    assert b.belief[2] > 0


def test_computation_accounting_matches_the_paper():
    g = LocalGraph(FirmwareParams())
    g.add_first_variable(0)
    g.add_variable(1, (0.1, 0.0), 0.05)
    odo = next(f for f in g.factors if isinstance(f, OdometryFactor))
    before = g.ops.flops
    g.fire(odo)
    # 13 for the factor's two messages, 3 per attached message for each belief update. x_1
    # knows only what the factor told it, so b - m carries nothing back to x_0 (guarded):
    # x_0 sums its prior only, x_1 its odometry message.
    assert g.ops.flops - before == paper.OPS_BETWEEN_FACTOR + 3 * 1 + 3 * 1


# --- agreement with a centralised least-squares solver -------------------------------------


def _least_squares(pos, sees, z_noise, sigma_prior, sigma_obs):
    """argmin of sum of priors N(0, sigma_prior) on every x_i and one observation factor
    x_j - x_i = z_ij (sigma_obs) per sighting, solved exactly in float64."""
    n = len(pos)
    rows, rhs, w = [], [], []
    for i in range(n):
        r = np.zeros(n)
        r[i] = 1
        rows.append(r), rhs.append(np.zeros(2)), w.append(1 / sigma_prior**2)
    for i, js in sees.items():
        for j in js:
            r = np.zeros(n)
            r[j], r[i] = 1, -1
            rows.append(r)
            rhs.append(np.subtract(pos[j], pos[i]) + np.array(z_noise.get((i, j), (0.0, 0.0))))
            w.append(1 / sigma_obs**2)
    A, b, W = np.array(rows), np.array(rhs), np.diag(w)
    return np.linalg.solve(A.T @ W @ A, A.T @ W @ b)


def _run_fixed_graph(pos, sees, z_noise, seconds):
    # t_node far beyond the run: one variable per robot, the graph never changes.
    p = FirmwareParams(n_robots=len(pos), t_node=1e6, t_message=1 / 60)
    lb = Loopback(pos, sees, p, seed=3, z_noise=z_noise)
    lb.run(seconds)
    gbp = np.array([lb.fw[i].export_graph()["variables"][-1]["mean"] for i in range(len(pos))])
    return gbp, _least_squares(pos, sees, z_noise, p.sigma_prior, p.sigma_position)


def test_loopy_graph_converges_to_least_squares():
    """A 5-robot ring with a chord (loops), inconsistent measurements, spread over 5 firmware."""
    pos = {0: (0.0, 0.0), 1: (0.45, 0.0), 2: (0.6, 0.4), 3: (0.2, 0.6), 4: (-0.2, 0.35)}
    sees = {0: (1, 4, 2), 1: (0, 2), 2: (1, 3), 3: (2, 4), 4: (3, 0)}
    z_noise = {(0, 1): (0.01, 0.0), (2, 3): (0.0, 0.02), (1, 2): (0.005, -0.01), (4, 0): (-0.015, 0.004)}
    gbp, ls = _run_fixed_graph(pos, sees, z_noise, seconds=120)
    rel_gbp = gbp - gbp[0]
    rel_ls = ls - ls[0]
    np.testing.assert_allclose(rel_gbp, rel_ls, atol=1e-4)
    # absolute means agree once the common (gauge) offset is removed
    np.testing.assert_allclose(gbp - gbp.mean(0), ls - ls.mean(0), atol=1e-4)
    # and the measurement inconsistency is really resolved the least-squares way, not ignored
    assert np.abs(rel_ls - (np.array(list(pos.values())) - pos[0])).max() > 3e-3


def test_tree_graph_matches_least_squares_absolutely():
    """On a tree GBP is exact: absolute means match too, gauge included."""
    pos = {0: (0.0, 0.0), 1: (0.4, 0.1), 2: (0.7, 0.4), 3: (0.5, -0.3)}
    sees = {0: (1,), 1: (2, 3)}
    z_noise = {(0, 1): (0.01, -0.02), (1, 3): (0.0, 0.015)}
    gbp, ls = _run_fixed_graph(pos, sees, z_noise, seconds=60)
    np.testing.assert_allclose(gbp, ls, atol=1e-4)


# --- the sliding window ----------------------------------------------------------------------


def _walking_pair(seconds, reanchor="marginal"):
    p = FirmwareParams(n_robots=3, reanchor=reanchor)
    pos = {0: (0.0, 0.0), 1: (0.3, 0.0), 2: (0.0, 0.3)}
    sees = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
    lb = Loopback(pos, sees, p, seed=1)
    lb.run(seconds)
    return lb


def test_window_never_exceeds_n_window_and_reanchors():
    lb = _walking_pair(0)
    p = lb.params
    for _ in range(12 * 60):
        lb.step()
        for fw in lb.fw.values():
            g = fw.export_graph()  # the firmware's graph, whatever holds it (arrays or objects)
            live = [v["ts"] for v in g["variables"]]
            assert len(live) <= p.n_window and live == sorted(live)
            priors = [f for f in g["factors"] if f["type"] == "prior"]
            assert len(priors) == 1 and priors[0]["ts"] == live[0]
            for f in g["factors"]:
                ends = [f["ts_a"], f["ts_b"]] if f["type"] == "odometry" else [f["ts"]]
                assert all(ts in live for ts in ends)
    assert all(fw.graph.n_variables == p.n_window for fw in lb.fw.values())


def test_marginal_reanchoring_keeps_the_belief():
    p = FirmwareParams(n_robots=1)
    g = LocalGraph(p)
    g.add_first_variable(0)
    for ts in range(1, p.n_window):
        g.add_variable(ts, (0.1, 0.05), 0.02)
        for f in list(g.factors):
            g.fire(f)
    second = g.variables[1]
    before = G.as_array(second.belief)
    g.add_variable(p.n_window, (0.1, 0.05), 0.02)  # prunes x_0: x_1 is re-anchored
    assert 0 not in g.variables and g.oldest is second
    np.testing.assert_allclose(G.as_array(second.belief), before, rtol=1e-5)
    assert any(isinstance(f, PriorFactor) and f.var is second for f in g.factors)


def test_factors_pointing_at_pruned_variables_disappear_on_both_sides():
    lb = _walking_pair(8)
    for i, fw in lb.fw.items():
        g = fw.export_graph()
        oldest = g["variables"][0]["ts"]
        # the peers' outward factors point at the same timesteps as our window (shared time)
        for j, other in lb.fw.items():
            if j == i:
                continue
            pointing_at_i = [f["ts"] for f in other.export_graph()["factors"]
                             if f["type"] == "observation" and f["peer"] == i]
            assert pointing_at_i and min(pointing_at_i) >= oldest
            # what the exchange asks for: the same factors, ascending
            assert other.graph.outward_timesteps(i) == tuple(sorted(pointing_at_i))
        # remote messages only from the other robots, and only into variables we still hold
        for v in g["variables"]:
            assert {m["robot"] for m in v["remote_messages"]} <= set(lb.fw) - {i}


def test_invalid_reply_removes_the_outward_factor():
    """A peer whose variable is gone answers 'invalid'; our factor on it must go."""
    from dsa.agent import exchange
    from dsa.protocol.wire import GbpResponse, WireItem

    p = FirmwareParams(n_robots=2)
    g = LocalGraph(p)
    g.add_first_variable(4)
    f = g.add_observation(peer=9, z=(0.3, 0.0))
    assert isinstance(f, ObservationFactor) and (9, 4) in g.outward
    exchange.apply_response(g, GbpResponse(9, 0, 1, (WireItem.invalid(4),), ()), eager=False)
    assert (9, 4) not in g.outward and f not in g.factors and f not in g.variables[4].factors
    assert list(g.outward_to(9)) == [] and g.outward_timesteps(9) == ()


# --- determinism -------------------------------------------------------------------------------


def _trace(seed):
    p = FirmwareParams(n_robots=3)
    pos = {0: (0.0, 0.0), 1: (0.3, 0.0), 2: (0.0, 0.3)}
    sees = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
    lb = Loopback(pos, sees, p, seed=seed)
    out = []
    for _ in range(600):
        lb.step()
        out.append(tuple(lb.last[i] for i in sorted(lb.last)))
    return out


def test_same_seed_same_outputs_different_seed_differs():
    a, b, c = _trace(5), _trace(5), _trace(6)
    assert a == b
    assert a != c


def test_firmware_generator_is_private():
    """Two firmware with the same (seed, id) agree even if the global numpy RNG is disturbed."""
    from dsa.protocol.frames import TickFrame

    f1, f2 = Firmware(2, 11), Firmware(2, 11)
    outs = []
    for fw in (f1, f2):
        np.random.seed(fw.id * 1000 + len(outs))  # noqa: NPY002 -- the global state the firmware must not use
        np.random.random(100)  # noqa: NPY002
        outs.append([fw.step(TickFrame(2, k, k / 60, 1 / 60, (0.5, 0.0))) for k in range(200)])
    assert outs[0] == outs[1]


# --- a new outward factor: no stand-in, first message at creation ---------------------------


def _graph_with_observation(**kw):
    g = LocalGraph(FirmwareParams(n_robots=2, **kw))
    g.add_first_variable(6)  # x_6 ~ N((0, 0), sigma_prior)
    f = g.add_observation(peer=9, z=(0.3, -0.1))
    assert isinstance(f, ObservationFactor)
    return g, f


def test_outward_factor_sends_nothing_to_its_variable_until_the_peer_belief_arrives():
    """The paper has no placeholder: fired before the peer's belief is known, an outward factor
    leaves its own variable alone; the first message once the belief is there is undamped."""
    g, f = _graph_with_observation()
    x6 = g.variables[6]
    before = G.as_array(x6.belief)
    g.fire(f)
    assert f.msg_a is None
    np.testing.assert_array_equal(G.as_array(x6.belief), before)
    f.remote_belief = G.from_moments(1.3, 0.9, 0.05)  # the peer believes y_6 at (1.3, 0.9)
    g.fire(f)
    expect = G.as_array(f.to_a(f.remote_belief))  # nothing delivered yet: b - m is the belief
    np.testing.assert_array_equal(G.as_array(f.msg_a), expect)  # undamped
    np.testing.assert_allclose(expect[:2] / expect[2], [1.0, 1.0], atol=1e-6)  # mu_y - z


def test_a_stand_in_sigma_restores_the_earlier_placeholder():
    g, f = _graph_with_observation(sigma_standin=0.3)
    g.fire(f)
    m = G.as_array(f.msg_a)
    np.testing.assert_allclose(m[:2] / m[2], [0.0, 0.0], atol=1e-6)  # own belief + z - z
    lam_standin = 1 / 0.3**2
    assert m[2] == pytest.approx(lam_standin * 2500 / (lam_standin + 2500), rel=1e-5)


def test_first_message_to_the_peer_is_computed_at_creation():
    """m_{f->y6} = N(mu(x_6) + z, 1/lam_x6 + sigma_position^2), there before any firing."""
    g, f = _graph_with_observation()
    m = G.as_array(f.remote_computed)
    np.testing.assert_allclose(m[:2] / m[2], [0.3, -0.1], atol=1e-6)
    np.testing.assert_allclose(m[2], 1 / (1.0**2 + 0.02**2), rtol=1e-5)
    assert g.ops.flops == 3 + (paper.OPS_BETWEEN_FACTOR + 1) // 2  # the prior's belief + one message
    _g_fired, f_fired = _graph_with_observation(first_message="fired")
    assert f_fired.remote_computed is None  # the earlier reading: only once fired at random


def test_the_reply_in_the_same_timestep_carries_the_new_message():
    """The paper's worked example: x has sensed y at ts 6 and asks y for {6}; y, which has
    sensed x too, replies with b(y_6) and m_{f->x6} in that same timestep, before y has fired
    its factor once. With first_message 'fired' the reply carries no message."""
    from dsa.agent import exchange

    for first, n_messages in (("creation", 1), ("fired", 0)):
        p = FirmwareParams(n_robots=2, first_message=first)
        x, y = LocalGraph(p), LocalGraph(p)
        x.add_first_variable(6)
        y.add_first_variable(6)
        x.add_observation(peer=1, z=(0.4, 0.0))   # robot 0 (x) sees robot 1 (y)
        y.add_observation(peer=0, z=(-0.4, 0.0))  # and y sees x
        resp = exchange.answer_request(y, 1, exchange.make_request(x, 0, 1, seq=1))
        assert [it.ts for it in resp.beliefs] == [6]
        assert len(resp.messages) == n_messages
        exchange.apply_response(x, resp, eager=False)
        x6 = x.variables[6]
        if n_messages:
            assert set(x6.remote) == {1}
            m = G.as_array(x6.remote[1])
            np.testing.assert_allclose(m[:2] / m[2], [-0.4, 0.0], atol=1e-6)  # mu(y_6) + z_yx
            mu = x6.mean()
            assert mu[0] < -0.15  # x_6's belief moved towards where y says x is
        else:
            assert x6.remote == {}
