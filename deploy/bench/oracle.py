"""`dsa bench oracle`: GBP against the exact solution (GTSAM), means and sigmas, over seeds.

For each seed: run the swarm in-process, export every robot's window, solve it as one linear
Gaussian graph in GTSAM, hold it still and iterate the firmware's own GBP to its fixed point
(deploy/oracle.py). Prints, per seed and pooled over seeds, how far GBP's means are from
GTSAM's (live, as exported, and at the fixed point) and sigma_GTSAM / sigma_GBP, the factor by
which GBP is overconfident: on the variables of components with loops, on the robots' newest
variables (the sigma a robot reports and DSA-KE adds to its carrier variances), and on trees
(1: GBP is exact there); and the newest variables' ratio live, as exported, before the graph
is held (live GBP has not taken in all the window holds yet). Needs gtsam (pip install -e '.[oracle]').
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from dsa.bench import Flags
from dsa.protocol import paper
from dsa.protocol.errors import SettingsError


def _quantiles(xs: list[float]) -> dict[str, float] | None:
    if not xs:
        return None
    q = np.percentile(xs, [0, 5, 50, 95, 100])
    return dict(zip(("min", "p5", "median", "p95", "max"), (float(v) for v in q)))


def _carrier_sigma(sigma_robot: float) -> float:
    """DSA-KE's carrier sigma at a sighting from the newest variable: sqrt(sigma_position^2 +
    sigma_robot^2) (agent/firmware.py step 4, with no odometry yet since x_ts)."""
    return float(np.hypot(paper.SIGMA_POSITION, sigma_robot))


def run(args: Flags) -> int:
    try:
        import gtsam  # noqa: F401
    except ImportError:
        from dsa.oracle import INSTALL_HINT
        raise SettingsError(f"the GTSAM oracle needs gtsam: {INSTALL_HINT}") from None
    if args.seeds < 1 or args.max_rounds < 1 or not args.tol > 0:
        raise SettingsError("--seeds and --max-rounds must be >= 1 and --tol > 0")
    from dsa import oracle
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    per_seed: list[dict[str, Any]] = []
    loopy, newest, newest_live, tree, fixed_err, live_err = [], [], [], [], [], []
    carrier_live, carrier_gbp, carrier_exact = [], [], []
    for seed in range(1, args.seeds + 1):
        settings = make_settings(seed=seed, duration=args.duration, robots=args.robots, arena=args.arena)
        firmware = run_inprocess(settings).firmware
        assert firmware is not None  # the in-process runner keeps its robots
        report = oracle.check_against_gtsam(firmware, args.max_rounds, args.tol)
        s = report.summary()
        live = {r.key: r for r in report.live}
        per_seed.append({"seed": seed, **s, "rows": [
            {"robot": r.key[0], "ts": r.key[1], "loopy": r.loopy, "newest": r.newest, "sigma_exact_m": r.sigma_exact,
             "mean_error_m": r.mean_error, "sigma_gbp_m": r.sigma_gbp,
             "live_mean_error_m": live[r.key].mean_error, "live_sigma_gbp_m": live[r.key].sigma_gbp}
            for r in report.rows]})
        on_loops = [r for r in report.rows if r.loopy]
        newest_rows = [r for r in on_loops if r.newest]
        newest_live_rows = [live[r.key] for r in newest_rows]
        loopy += [r.sigma_ratio for r in on_loops]
        newest += [r.sigma_ratio for r in newest_rows]
        newest_live += [r.sigma_ratio for r in newest_live_rows]
        carrier_live += [_carrier_sigma(r.sigma_gbp) for r in newest_live_rows]
        carrier_gbp += [_carrier_sigma(r.sigma_gbp) for r in newest_rows]
        carrier_exact += [_carrier_sigma(r.sigma_exact) for r in newest_rows]
        tree += [r.sigma_ratio for r in report.rows if not r.loopy]
        fixed_err.append(s["fixed_point"]["mean_error_max_m"])
        live_err.append(s["live"]["mean_error_max_m"])
        fp = s["fixed_point"]
        print(f"seed {seed}: {s['rounds']} rounds{'' if s['converged'] else ' (not converged)'}, "
              f"mean error {fp['mean_error_max_m']:.2g} m", file=sys.stderr, flush=True)
    out: dict[str, Any] = {
        "settings": {"seeds": args.seeds, "robots": args.robots, "arena_m": args.arena,
                     "duration_s": args.duration, "max_rounds": args.max_rounds, "tol_m": args.tol},
        "seeds": per_seed,
        "pooled": {
            "not_converged": sum(1 for s in per_seed if not s["converged"]),
            "mean_error_max_m": {"fixed_point": _quantiles(fixed_err), "live": _quantiles(live_err)},
            "sigma_ratio_loopy": _quantiles(loopy),
            "sigma_ratio_loopy_newest": _quantiles(newest),
            "sigma_ratio_loopy_newest_live": _quantiles(newest_live),
            "sigma_ratio_tree": _quantiles(tree),
            "carrier_sigma_newest_live_m": _quantiles(carrier_live),
            "carrier_sigma_newest_gbp_m": _quantiles(carrier_gbp),
            "carrier_sigma_newest_exact_m": _quantiles(carrier_exact),
            "loopy_variables": len(loopy),
            "tree_variables": len(tree),
        },
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(format_table(out))
    return 0


def format_table(out: dict[str, Any]) -> str:
    """The summary table of `run`'s JSON object: one row per seed, then the pooled figures."""
    st = out["settings"]
    lines: list[str] = []
    add = lines.append
    add(f"GBP against GTSAM: {st['robots']} robots, {st['arena_m']:g} m arena, graph held after "
          f"{st['duration_s']:g} s, {st['seeds']} seeds")
    add(f"  {'seed':>4} {'vars':>5} {'obs':>4} {'linked':>6} {'rounds':>6}  {'max |dmu| [m]':>19}  "
          f"{'sigma_GTSAM / sigma_GBP':>23}")
    add(f"  {'':>4} {'':>5} {'':>4} {'robots':>6} {'':>6}  {'live':>9} {'fixed':>9}  "
          f"{'loopy: min median max':>23}  newest: median max")
    for s in out["seeds"]:
        fp = s["fixed_point"]
        lo, nw = fp["sigma_ratio_loopy"], fp["sigma_ratio_loopy_newest"]
        ratios = f"{lo['min']:.2f} {lo['median']:.2f} {lo['max']:.2f}" if lo else "-"
        new = f"{nw['median']:.2f} {nw['max']:.2f}" if nw else "-"
        rounds = f"{s['rounds']}{'' if s['converged'] else '*'}"
        add(f"  {s['seed']:>4} {s['variables']:>5} {s['observations']:>4} {s['robots_linked']:>6} {rounds:>6}  "
              f"{s['live']['mean_error_max_m']:9.3f} {fp['mean_error_max_m']:9.1e}  {ratios:>23}  {new:>18}")
    p = out["pooled"]

    def line(label: str, q: dict[str, float] | None, fmt: str = "{:.2f}") -> None:
        if q is None:
            add(f"  {label:48s} -")
        else:
            add(f"  {label:48s} median {fmt.format(q['median'])}  [p5 {fmt.format(q['p5'])}, "
                  f"p95 {fmt.format(q['p95'])}]  min {fmt.format(q['min'])}  max {fmt.format(q['max'])}")

    add("pooled over seeds" + (f" ({p['not_converged']} not converged: *)" if p["not_converged"] else ""))
    line("max |mu_GBP - mu_GTSAM| at the fixed point [m]", p["mean_error_max_m"]["fixed_point"], "{:.2g}")
    line("max |mu_GBP - mu_GTSAM| live, as exported [m]", p["mean_error_max_m"]["live"], "{:.3f}")
    line(f"sigma ratio, loopy ({p['loopy_variables']} variables)", p["sigma_ratio_loopy"])
    line("sigma ratio, loopy, robots' newest variables", p["sigma_ratio_loopy_newest"])
    line("the same, live (what the robots report)", p["sigma_ratio_loopy_newest_live"])
    line(f"sigma ratio, trees ({p['tree_variables']} variables)", p["sigma_ratio_tree"], "{:.5f}")
    line("DSA-KE carrier sigma, live sigma_robot [m]", p["carrier_sigma_newest_live_m"], "{:.3f}")
    line("DSA-KE carrier sigma, GBP's fixed point [m]", p["carrier_sigma_newest_gbp_m"], "{:.3f}")
    line("DSA-KE carrier sigma, GTSAM's sigma [m]", p["carrier_sigma_newest_exact_m"], "{:.3f}")
    return "\n".join(lines)
