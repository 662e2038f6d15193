"""GBP against the exact solution: every robot's window as one linear Gaussian graph in GTSAM.

Each robot's local factor graph (`Firmware.export_graph()`, what `dsa sim --export-graph`
writes) is a fragment of one swarm-wide graph over the variables (robot, ts): anchors are
GTSAM PriorFactorPoint2, odometry and observations are BetweenFactorPoint2 with
h(x_a, x_b) = x_b - x_a and isotropic noise, exactly the firmware's measurement models. Every
factor is linear, so GTSAM's solution is the exact posterior: its means are the marginal
means and `gtsam.Marginals` gives the exact marginal covariances.

Loopy GBP, at a fixed point, has exactly those means (Weiss & Freeman 2001) and variances
that are too small on loops (the graph is attractive: every off-diagonal of its information
matrix is negative, so GBP's variances are lower bounds; Malioutov, Johnson & Willsky 2006),
exact on a tree. A live export is a few cm off the exact means because GBP lags the sliding
window, so `hold_fixed_point` holds the graphs still (no new variables, no new factors) and
runs the firmware's own factor updates (`LocalGraph.fire`) and exchanges (`agent.exchange`
over the naive wire bytes, as `Firmware` does) in a fixed order until no mean moves.

Rules: the exported data alone builds the GTSAM graph (anything the export leaves out, the
comparison cannot see); gtsam is imported only here, lazily, so `dsa` runs without it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dsa.agent import exchange
from dsa.protocol import wire

if TYPE_CHECKING:
    from dsa.agent.firmware import Firmware

Key = tuple[int, int]
"""A swarm variable: (robot id, timestep)."""

INSTALL_HINT = "pip install gtsam (or pip install -e '.[oracle]')"


@dataclass(frozen=True)
class Estimate:
    """A variable's Gaussian: mean [m; the swarm graph's frame] and isotropic sigma [m]."""

    mean: tuple[float, float]
    sigma: float


@dataclass(frozen=True)
class Prior:
    """An anchor: x = mean, isotropic sigma [m]."""

    key: Key
    mean: tuple[float, float]
    sigma: float


@dataclass(frozen=True)
class Between:
    """x_b - x_a = z, isotropic sigma [m]: odometry (same robot) or observation (a to its peer)."""

    kind: str
    a: Key
    b: Key
    z: tuple[float, float]
    sigma: float


@dataclass
class SwarmGraph:
    """The union of every robot's exported window as one factor graph."""

    variables: list[Key] = field(default_factory=list)
    priors: list[Prior] = field(default_factory=list)
    betweens: list[Between] = field(default_factory=list)
    dangling: int = 0
    """Observations whose peer variable is in no exported window (the firmware drops them on
    the next exchange: the peer answers 'invalid'); left out of the graph."""

    def observations(self) -> list[Between]:
        return [f for f in self.betweens if f.kind == "observation"]

    def components(self) -> list[set[Key]]:
        """Connected components (variables linked by between factors), largest first."""
        parent = {k: k for k in self.variables}

        def root(k: Key) -> Key:
            while parent[k] != k:
                parent[k] = parent[parent[k]]
                k = parent[k]
            return k

        for f in self.betweens:
            parent[root(f.a)] = root(f.b)
        groups: dict[Key, set[Key]] = {}
        for k in self.variables:
            groups.setdefault(root(k), set()).add(k)
        return sorted(groups.values(), key=len, reverse=True)

    def loopy(self) -> set[Key]:
        """Variables of components with a loop (more between factors than a spanning tree has):
        there GBP's variances are approximate; everywhere else GBP is exact."""
        out: set[Key] = set()
        for comp in self.components():
            edges = sum(1 for f in self.betweens if f.a in comp)
            if edges > len(comp) - 1:
                out |= comp
        return out


def _mean_sigma(g: Mapping[str, Any]) -> tuple[tuple[float, float], float]:
    lam = float(g["lam"])
    return (g["eta"][0] / lam, g["eta"][1] / lam), lam ** -0.5


def swarm_graph(exports: Iterable[Mapping[str, Any]]) -> SwarmGraph:
    """Every robot's exported window (Firmware.export_graph()) joined into one graph."""
    exports = list(exports)
    sg = SwarmGraph()
    for e in exports:
        sg.variables += [(int(e["robot"]), int(v["ts"])) for v in e["variables"]]
    known = set(sg.variables)
    for e in exports:
        r = int(e["robot"])
        for f in e["factors"]:
            if f["type"] == "prior":
                mean, sigma = _mean_sigma(f["factor"])
                sg.priors.append(Prior((r, int(f["ts"])), mean, sigma))
            elif f["type"] == "odometry":
                sg.betweens.append(Between("odometry", (r, int(f["ts_a"])), (r, int(f["ts_b"])),
                                           tuple(f["z"]), float(f["sigma"])))
            elif f["type"] == "observation":
                peer = (int(f["peer"]), int(f["ts"]))
                if peer not in known:
                    sg.dangling += 1
                    continue
                sg.betweens.append(Between("observation", (r, int(f["ts"])), peer, tuple(f["z"]),
                                           float(f["sigma"])))
            else:
                raise ValueError(f"robot {r}: unknown factor type {f['type']!r} in the export")
    return sg


def exact_marginals(sg: SwarmGraph) -> dict[Key, Estimate]:
    """GTSAM's exact marginal mean and sigma of every variable of the swarm graph."""
    try:
        import gtsam
    except ImportError as exc:
        raise ImportError(f"the GTSAM oracle needs gtsam: {INSTALL_HINT}") from exc
    index = {k: i for i, k in enumerate(sg.variables)}
    graph = gtsam.NonlinearFactorGraph()
    iso = gtsam.noiseModel.Isotropic.Sigma
    for p in sg.priors:
        graph.add(gtsam.PriorFactorPoint2(index[p.key], np.array(p.mean), iso(2, p.sigma)))
    for f in sg.betweens:
        graph.add(gtsam.BetweenFactorPoint2(index[f.a], index[f.b], np.array(f.z), iso(2, f.sigma)))
    initial = gtsam.Values()
    for i in index.values():
        initial.insert(i, np.zeros(2))
    # Linear factors: one Gauss-Newton step is the exact solution; the optimizer checks that.
    values = gtsam.GaussNewtonOptimizer(graph, initial).optimize()
    marginals = gtsam.Marginals(graph, values)
    out = {}
    for k, i in index.items():
        cov = marginals.marginalCovariance(i)
        mx, my = values.atPoint2(i)
        out[k] = Estimate((float(mx), float(my)), float(np.sqrt(0.5 * (cov[0, 0] + cov[1, 1]))))
    return out


def gbp_estimates(exports: Iterable[Mapping[str, Any]]) -> dict[Key, Estimate]:
    """Every variable's GBP belief as exported (mean and sigma)."""
    out = {}
    for e in exports:
        for v in e["variables"]:
            if v["belief"] is not None and v["belief"]["lam"] > 0:
                mean, sigma = _mean_sigma(v["belief"])
                out[(int(e["robot"]), int(v["ts"]))] = Estimate(mean, sigma)
    return out


# --- GBP held still ---------------------------------------------------------------------


@dataclass(frozen=True)
class FixedPoint:
    """How `hold_fixed_point` ended."""

    rounds: int
    converged: bool
    """True when no mean moved by more than `tol` over the last `check_every` rounds."""
    last_change: float
    """The largest move of any mean over the last `check_every` rounds [m]."""


def _partners(fws: Mapping[int, Firmware]) -> dict[int, list[int]]:
    """Robot -> the robots it shares an outward factor with (either way), ascending."""
    out: dict[int, set[int]] = {i: set() for i in fws}
    for i, fw in fws.items():
        for f in fw.export_graph()["factors"]:
            peer = f.get("peer")
            if f["type"] == "observation" and peer in fws:
                out[i].add(peer)
                out[peer].add(i)
    return {i: sorted(s) for i, s in out.items()}


def _exchange(fws: Mapping[int, Firmware], a: int, b: int, seq: int) -> None:
    """a asks b and applies the answer: the firmware's request, answer and apply, through the
    wire bytes (Firmware._receive does the same calls)."""
    req = wire.decode(wire.encode(exchange.make_request(fws[a].graph, a, b, seq)))
    assert isinstance(req, wire.GbpRequest)
    payload = exchange.answer_payload(fws[b].graph, b, req)
    src, _, _, n_beliefs, _ = wire.response_header(payload)
    exchange.apply_payload(fws[a].graph, src, n_beliefs, payload, fws[a].p.eager)


def _means(fws: Mapping[int, Firmware]) -> np.ndarray:
    return np.array([v["mean"] for fw in fws.values() for v in fw.export_graph()["variables"]])


def hold_fixed_point(fws: Mapping[int, Firmware], max_rounds: int = 5000, tol: float = 1e-5,
                     check_every: int = 50) -> FixedPoint:
    """Iterate the firmware's GBP on graphs held still until no mean moves.

    One round, robot by robot in id order: fire every local factor in creation order and then
    in reverse (a forward-backward sweep along the window's chain), then exchange with every
    robot it shares an outward factor with, both ways, in id order. The order is fixed, so the
    result is deterministic; damping and every other setting are the firmware's own. Stops
    when no mean moved by more than `tol` [m] over `check_every` rounds, or at `max_rounds`.
    """
    fws = dict(sorted(fws.items()))
    partners = _partners(fws)
    seq = 0
    before = _means(fws)
    change = float("inf")
    for rnd in range(1, max_rounds + 1):
        for i, fw in fws.items():
            g = fw.graph
            sweep = list(range(g.n_factors))  # firing adds and removes no factor
            for k in sweep + sweep[::-1]:
                g.fire_at(k)
            for j in partners[i]:
                for a, b in ((i, j), (j, i)):
                    seq = (seq + 1) & 0xFFFF
                    _exchange(fws, a, b, seq)
        if rnd % check_every == 0:
            now = _means(fws)
            change = float(np.abs(now - before).max()) if len(now) == len(before) else float("inf")
            before = now
            if change <= tol:
                return FixedPoint(rnd, True, change)
    return FixedPoint(max_rounds, False, change)


# --- the comparison ---------------------------------------------------------------------


@dataclass(frozen=True)
class Row:
    """One variable: GBP against GTSAM."""

    key: Key
    mean_error: float
    """|mu_GBP - mu_GTSAM| [m]."""
    sigma_gbp: float
    sigma_exact: float
    loopy: bool
    """In a component with a loop (GBP's sigma approximate there, exact elsewhere)."""
    newest: bool
    """The robot's newest variable, whose sigma the robot reports (Telemetry.sigma) and adds to
    its carrier variances (DSA-KE)."""

    @property
    def sigma_ratio(self) -> float:
        """sigma_GTSAM / sigma_GBP: how many times overconfident GBP is (1 = exact)."""
        return self.sigma_exact / self.sigma_gbp


def compare(gbp: Mapping[Key, Estimate], exact: Mapping[Key, Estimate], loopy: set[Key]) -> list[Row]:
    """One row per variable of the exact solution; a variable GBP has no belief for is an error."""
    missing = sorted(set(exact) - set(gbp))
    if missing:
        raise ValueError(f"GBP has no belief for {len(missing)} variables, e.g. {missing[0]}")
    newest: dict[int, int] = {}
    for r, ts in exact:
        newest[r] = max(ts, newest.get(r, ts))
    rows = []
    for k in sorted(exact):
        g, x = gbp[k], exact[k]
        err = float(np.hypot(g.mean[0] - x.mean[0], g.mean[1] - x.mean[1]))
        rows.append(Row(k, err, g.sigma, x.sigma, k in loopy, newest[k[0]] == k[1]))
    return rows


def summarise(rows: Sequence[Row]) -> dict[str, Any]:
    """Max mean error, and sigma_GTSAM / sigma_GBP (min, median, max) on loopy components, on
    their robots' newest variables, and on tree components (1 where GBP is exact)."""

    def spread(xs: list[float]) -> dict[str, float] | None:
        if not xs:
            return None
        q = np.percentile(xs, [0, 50, 100])
        return {"min": float(q[0]), "median": float(q[1]), "max": float(q[2])}

    return {
        "variables": len(rows),
        "mean_error_max_m": max((r.mean_error for r in rows), default=0.0),
        "sigma_ratio_loopy": spread([r.sigma_ratio for r in rows if r.loopy]),
        "sigma_ratio_loopy_newest": spread([r.sigma_ratio for r in rows if r.loopy and r.newest]),
        "sigma_ratio_tree": spread([r.sigma_ratio for r in rows if not r.loopy]),
        "sigma_gbp_loopy_newest_m": spread([r.sigma_gbp for r in rows if r.loopy and r.newest]),
        "sigma_exact_loopy_newest_m": spread([r.sigma_exact for r in rows if r.loopy and r.newest]),
    }


# --- the whole check ------------------------------------------------------------------------


@dataclass
class OracleReport:
    """A swarm's windows checked against GTSAM, live and at GBP's fixed point."""

    graph: SwarmGraph
    """The swarm graph built from the export before holding it still."""
    exact: dict[Key, Estimate]
    live: list[Row]
    """GBP's beliefs as exported, against GTSAM: they lag the sliding window."""
    fixed_point: FixedPoint
    rows: list[Row]
    """GBP's beliefs at the fixed point of the held graph, against GTSAM."""
    held: bool
    """The held graph kept every factor of the export (the dangling ones aside)."""

    def ok(self, tol: float = 1e-3) -> bool:
        """Converged, held still, and every mean within `tol` [m] of GTSAM's."""
        return (self.fixed_point.converged and self.held
                and max((r.mean_error for r in self.rows), default=0.0) <= tol)

    def summary(self) -> dict[str, Any]:
        g = self.graph
        robots_linked = {k[0] for f in g.observations() for k in (f.a, f.b)}
        return {
            "variables": len(g.variables),
            "observations": len(g.observations()),
            "dangling_observations": g.dangling,
            "robots_linked": len(robots_linked),
            "components": [len(c) for c in g.components()],
            "loopy_variables": len(g.loopy()),
            "rounds": self.fixed_point.rounds,
            "converged": self.fixed_point.converged,
            "last_change_m": self.fixed_point.last_change,
            "held": self.held,
            "live": summarise(self.live),
            "fixed_point": summarise(self.rows),
        }


def check_against_gtsam(fws: Mapping[int, Firmware], max_rounds: int = 5000, tol: float = 1e-5,
                        check_every: int = 50) -> OracleReport:
    """Export every robot's window, solve it with GTSAM, hold it still, iterate GBP to its
    fixed point (this changes the firmware's state: pass copies to keep the originals), and
    compare both the live and the fixed-point beliefs with GTSAM's marginals."""
    fws = dict(sorted(fws.items()))
    exports = [fw.export_graph() for fw in fws.values()]
    sg = swarm_graph(exports)
    exact = exact_marginals(sg)
    loopy = sg.loopy()
    live = compare(gbp_estimates(exports), exact, loopy)
    fp = hold_fixed_point(fws, max_rounds, tol, check_every)
    after_exports = [fw.export_graph() for fw in fws.values()]
    after = swarm_graph(after_exports)
    held = (after.variables, after.priors, after.betweens) == (sg.variables, sg.priors, sg.betweens)
    rows = compare(gbp_estimates(after_exports), exact, loopy)
    return OracleReport(sg, exact, live, fp, rows, held)
