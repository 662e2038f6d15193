"""Where an answer lands in the receiver's window, and whether it can still reach the present.

Why: an answer (the peer's beliefs and its outward factors' messages, agent/exchange.py)
lands on the receiver's variable of the answer's timestep. The present is the receiver's
newest variable: p_robot is its mean plus odometry. Information that lands d timesteps
behind the newest reaches it only through d odometry factors fired in order, at random, one
factor of the window per t_message, while a new variable is appended every t_node. So the
age at which answers land decides whether they can move the present at all: with radio
latency a round trip of 2L ages every answer by 2L / t_node timesteps (docs/results.md,
"a radio that is late").

This measures it on the in-process runner with the default firmware, unchanged: the
receiving end of the exchange (agent.exchange.apply_payload) is wrapped in this process to
record, for every item of every answer, its age (receiver's newest ts - item ts) and whether
its factor or variable was still in the window; with ``--discard-from K`` the wrapper drops
the items that land K or more timesteps behind the present before the firmware sees them,
a counterfactual: if the result is bit-identical, those items never changed the present.

    python bench/answer_age.py                                # latency 0 and 2 s, 20 seeds
    python bench/answer_age.py --latency 0,0.5 --discard-from 2 --seeds 20
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from scipy import stats

from dsa.agent import exchange
from dsa.protocol import wire
from dsa.protocol.wire import INVALID_FLAG
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings


@contextmanager
def traced_answers(ages: collections.Counter, gone: collections.Counter,
                   discard_from: int | None) -> Iterator[None]:
    """Wrap exchange.apply_payload: count every answer item by its age, optionally drop old ones.

    ages[(kind, age)] counts items whose factor ("belief") or variable ("message") was in the
    window; gone[kind] those whose target had already left it. Items dropped by
    `discard_from` are counted too (they did land there; the firmware just never sees them).
    """
    original: Callable = exchange.apply_payload

    def apply_payload(graph, peer: int, n_beliefs: int, payload: bytes, eager: bool) -> None:
        _, _, _, _, flat = wire.decode_response_flat(payload)  # raises as the firmware's intake would
        newest = graph.newest_ts
        kept: list = []
        kept_beliefs = 0
        for k in range(0, len(flat), 4):
            is_belief = k < 4 * n_beliefs
            ts = flat[k] & ~INVALID_FLAG
            live = graph.has_outward(peer, ts) if is_belief else graph.has_variable(ts)
            kind = "belief" if is_belief else "message"
            age = newest - ts
            if live:
                ages[(kind, age)] += 1
            else:
                gone[kind] += 1
            if discard_from is None or age < discard_from:
                kept += flat[k:k + 4]
                kept_beliefs += is_belief
        graph.apply_flat(peer, kept_beliefs, tuple(kept), eager)  # the same kernel as the payload's

    exchange.apply_payload = apply_payload
    try:
        yield
    finally:
        exchange.apply_payload = original


def one_run(seed: int, latency: float, duration: float, discard_from: int | None,
            ages: collections.Counter, gone: collections.Counter) -> dict:
    s = make_settings(seed=seed, duration=duration, robots=10, arena=5.0, radio_latency=latency)
    with traced_answers(ages, gone, discard_from):
        r = run_inprocess(s)
    res = r.world.results()
    pos = np.array([fw._p_robot() for fw in r.firmware.values()])  # type: ignore[union-attr]
    return {"t_conv": res["t_conv_s"], "r_error": r.world.r_error_last(), "p_robot": pos}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--latency", default="0,2", help="extra one-way radio latencies [s], comma-separated")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run")
    ap.add_argument("--discard-from", type=int, default=None, metavar="K",
                    help="also run every seed with the answer items that land K or more timesteps "
                         "behind the present dropped, and compare (0: drop every answer)")
    a = ap.parse_args(argv)
    for lat in (float(x) for x in a.latency.split(",")):
        ages: collections.Counter = collections.Counter()
        gone: collections.Counter = collections.Counter()
        base = []
        for seed in range(1, a.seeds + 1):
            base.append(one_run(seed, lat, a.duration, None, ages, gone))
            print(f"latency {lat:g} s: seed {seed} done", file=sys.stderr)
        print(f"\nextra one-way latency {lat:g} s, {a.seeds} seeds, 10 robots, 5 m arena, {a.duration:g} s")
        for kind in ("belief", "message"):
            live = {age: n for (k, age), n in ages.items() if k == kind}
            total = sum(live.values()) + gone[kind]
            if not total:
                print(f"  {kind} items: none arrived")
                continue
            cells = ", ".join(f"{age}: {100 * n / total:.1f} %" for age, n in sorted(live.items()) if n / total >= 0.001)
            print(f"  {kind} items: {total}; landed at age (timesteps behind the newest) {cells}; "
                  f"target gone {100 * gone[kind] / total:.1f} %")
        conv = [r["t_conv"] for r in base if r["t_conv"] is not None]
        print(f"  t_conv: {len(conv)}/{len(base)} converged, median "
              f"{statistics.median(conv):.1f} s" if conv else f"  t_conv: 0/{len(base)} converged")
        if a.discard_from is None:
            continue
        cf = [one_run(seed, lat, a.duration, a.discard_from, collections.Counter(), collections.Counter())
              for seed in range(1, a.seeds + 1)]
        same = sum(bool(np.array_equal(x["p_robot"], y["p_robot"])) for x, y in zip(base, cf))
        print(f"  items landing {a.discard_from}+ timesteps behind dropped: every robot's final p_robot "
              f"bit-identical in {same} of {len(base)} seeds")
        cap = a.duration
        x = [r["t_conv"] if r["t_conv"] is not None else cap for r in base]
        y = [r["t_conv"] if r["t_conv"] is not None else cap for r in cf]
        diff = [b - c for b, c in zip(y, x)]
        if any(diff):
            p = stats.wilcoxon(y, x).pvalue
            print(f"  t_conv with them dropped minus without (never = {cap:g} s): median {statistics.median(diff):+.1f} s, "
                  f"later in {sum(d > 0 for d in diff)} of {len(diff)} seeds, Wilcoxon p = {p:.2g}")
        else:
            print("  t_conv unchanged in every seed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
