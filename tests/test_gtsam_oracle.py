"""GTSAM as the oracle of the firmware's GBP: at a fixed point, GBP's means are the exact ones.

A short in-process swarm (5 robots, 20 s) has robots that observed each other. Every robot's
window (what `dsa sim --export-graph` writes) becomes one linear Gaussian graph in GTSAM, the
graph is held still, and the firmware's own factor updates and exchanges run to their fixed
point (deploy/oracle.py). Whatever the firmware's live schedule (when factors fire, when a
new outward factor's first message goes out), loopy GBP's fixed point has GTSAM's marginal
means; its sigmas are exact on trees and too small on loops. The negative checks break the
message formula, the cavity and the exchange on purpose and show the check fails; they run
on the reference LocalGraph (tests/reference/factor_graph.py), whose methods can be patched, where the
firmware's compiled array kernels cannot: the two are the same bits (tests/test_graph_arrays.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from dsa import oracle
from dsa.agent.gaussian import ONE32
from dsa.protocol import paper
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings, replace_firmware
from tests.reference.factor_graph import BetweenFactor, LocalGraph

gtsam = pytest.importorskip("gtsam", reason="the GTSAM oracle needs gtsam (pip install -e '.[test]')")

SWARM = {"seed": 1, "robots": 5, "arena": 3.0, "duration": 20.0}
"""A seed where 4 of the 5 robots observed each other (one loopy component) and one did not
(a tree: its chain alone)."""
TOL_MEAN = 1e-3
"""|mu_GBP - mu_GTSAM| at the fixed point [m]; float32 GBP reaches about 2e-5 m here."""
NEGATIVE_ROUNDS = 400
"""The negative checks' round budget: the undamped firmware converges in about 200 rounds."""


@pytest.fixture(scope="module")
def swarm() -> oracle.OracleReport:
    result = run_inprocess(make_settings(**SWARM))
    return oracle.check_against_gtsam(result.firmware)


class _Reference:
    """Stands in for RowGraph in agent/firmware.py: `RowGraph.alone(params)` makes the reference graph."""

    alone = LocalGraph


@pytest.fixture(scope="module")
def undamped_firmware() -> dict:
    """The same swarm with r_damp = 0: damping does not move a fixed point, only the way there,
    so the negative checks reach their (wrong) fixed points in a few hundred rounds."""
    with pytest.MonkeyPatch.context() as mp:  # the reference graph: its methods can be broken on purpose
        mp.setattr("dsa.agent.firmware.RowGraph", _Reference)
        result = run_inprocess(replace_firmware(make_settings(**SWARM), r_damp=0.0))
    assert all(type(fw.graph) is LocalGraph for fw in result.firmware.values())
    return result.firmware


def test_the_swarm_graph_links_robots_through_loops(swarm):
    """The precondition: the seed gives a graph the check means something on (if a change of
    the walk breaks this, pick another seed in SWARM)."""
    s = swarm.summary()
    assert s["robots_linked"] >= 3 and s["observations"] >= 6, s
    assert s["loopy_variables"] >= 3 * paper.N_WINDOW, s  # at least 3 robots' windows on loops
    assert any(not r.loopy for r in swarm.rows), "no tree component: the sigma check on trees has nothing to test"


def test_gbp_fixed_point_means_match_gtsam(swarm):
    fp = swarm.fixed_point
    assert fp.converged, f"GBP did not reach a fixed point in {fp.rounds} rounds (last change {fp.last_change:.2g} m)"
    assert swarm.held, "holding the graph still changed its factors"
    worst = max(swarm.rows, key=lambda r: r.mean_error)
    assert worst.mean_error <= TOL_MEAN, f"variable {worst.key}: GBP {worst.mean_error:.2g} m from GTSAM"
    # the live export lags the sliding window: the check is not passed by the export already
    assert max(r.mean_error for r in swarm.live) > 10 * TOL_MEAN


def test_gbp_sigma_is_exact_on_trees_and_overconfident_on_loops(swarm):
    tree = [r for r in swarm.rows if not r.loopy]
    loopy = [r for r in swarm.rows if r.loopy]
    np.testing.assert_allclose([r.sigma_gbp for r in tree], [r.sigma_exact for r in tree], rtol=1e-4)
    # an attractive Gaussian graph: GBP's variances are lower bounds (never underconfident) ...
    assert min(r.sigma_ratio for r in loopy) > 1 - 1e-4
    # ... and the loops through observations make them visibly too small (usual loopy-GBP error)
    assert max(r.sigma_ratio for r in loopy) > 2.0


def test_exact_marginals_match_a_dense_least_squares_solve(swarm):
    """The oracle itself: GTSAM's answer equals the normal equations of the same graph solved
    densely in float64 (catches a sigma passed as a variance, or a between factor reversed)."""
    g = swarm.graph
    index = {k: i for i, k in enumerate(g.variables)}
    n = len(index)
    H = np.zeros((n, n))
    b = np.zeros((n, 2))
    for p in g.priors:
        i, w = index[p.key], p.sigma ** -2
        H[i, i] += w
        b[i] += w * np.array(p.mean)
    for f in g.betweens:
        a, c, w = index[f.a], index[f.b], f.sigma ** -2
        H[a, a] += w
        H[c, c] += w
        H[a, c] -= w
        H[c, a] -= w
        b[a] -= w * np.array(f.z)
        b[c] += w * np.array(f.z)
    mean = np.linalg.solve(H, b)
    sigma = np.sqrt(np.diag(np.linalg.inv(H)))
    for k, i in index.items():
        x = swarm.exact[k]
        np.testing.assert_allclose(x.mean, mean[i], atol=1e-9)
        np.testing.assert_allclose(x.sigma, sigma[i], rtol=1e-7)


# --- the check fails when GBP is broken -------------------------------------------------------


def _paper_message(self, inc):
    """The paper's printed factor-to-variable message, ((1 - alpha) eta_f + alpha eta_p,
    alpha lam_p) with eta_f = lam_f z, used towards either end: right towards x_b, the wrong
    sign of z towards x_a (docs/design.md section 3.5: "do not copy it")."""
    ex, ey, lam = inc
    alpha = self.lam_f / (self.lam_f + lam)
    keep = ONE32 - alpha
    return (keep * self.lam_f * self.zx + alpha * ex, keep * self.lam_f * self.zy + alpha * ey, alpha * lam)


def _no_cavity(self, v, delivered):
    """The variable-to-factor message is the whole belief: the factor's own last message is
    not subtracted, so it hears its own voice back (double counting)."""
    return v.belief


def _remote_messages_dropped(self, ts, peer, msg):
    """An answer's messages for our variables are never stored (None: nothing to update), so
    never folded into beliefs."""


BUGS = {
    "none": [],
    "paper_message": [(BetweenFactor, "to_a", _paper_message), (BetweenFactor, "to_b", _paper_message)],
    "no_cavity": [(LocalGraph, "_incoming", _no_cavity)],
    "remote_messages_dropped": [(LocalGraph, "set_remote_message", _remote_messages_dropped)],
}


@pytest.mark.parametrize("bug", list(BUGS))
def test_the_check_fails_when_gbp_is_broken(bug, undamped_firmware, monkeypatch):
    """The same check, on a copy of the same held graph, with one deliberate bug in the GBP
    the firmware runs: the correct firmware passes, each bug fails by far more than the
    tolerance. Each of these bugs converges to a wrong fixed point, so convergence alone
    would not catch it: the comparison of the means with GTSAM does."""
    fws = copy.deepcopy(undamped_firmware)
    for owner, name, fn in BUGS[bug]:
        monkeypatch.setattr(owner, name, fn)
    with np.errstate(over="ignore", invalid="ignore"):
        report = oracle.check_against_gtsam(fws, max_rounds=NEGATIVE_ROUNDS)
    err = max(r.mean_error for r in report.rows)
    if bug == "none":
        assert report.ok(TOL_MEAN), report.summary()
    else:
        assert not report.ok(TOL_MEAN)
        assert err > 10 * TOL_MEAN, f"{bug}: GBP only {err:.2g} m from GTSAM"
