"""What one robot's GBP exchange costs: a request answered, a response applied (Firmware._receive).

Why: at hundreds of robots the exchange is most of the batched firmware's tick (one request,
one answer and one application per robot every t_message), and its cost is a few calls per
packet that no whole-run figure isolates. This runs a 10-robot swarm long enough for its
robots to have met, takes the pair with the most outward factors between them, and times
the intake of one request (the answer built and encoded) and of one response (decoded and
folded in), each the median of several timeit rounds.

    python bench/exchange_cost.py
    python bench/exchange_cost.py --warmup 60 --rounds 9
"""

from __future__ import annotations

import argparse
import statistics
import timeit

from dsa.agent import exchange, graph_arrays
from dsa.agent.firmware import Firmware
from dsa.protocol import wire
from dsa.protocol.frames import Packet
from dsa.settings import make_settings
from dsa.world.core import World


def exchange_cost(warmup: float, rounds: int, calls: int, seed: int) -> dict:
    s = make_settings(seed=seed, duration=warmup, robots=10, arena=5.0)
    w = World(s.world, s.seed)
    graph_arrays.warm()
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    for _ in range(s.n_ticks):
        w.step({f.robot_id: fws[f.robot_id].step(f) for f in w.frames()})
    a, b = max(((a, b) for a in fws for b in fws if a != b),
               key=lambda ab: len(fws[ab[0]].graph.outward_timesteps(ab[1])))
    req = exchange.make_request(fws[a].graph, a, b, 7)
    request = Packet(a, b, wire.encode(req))
    response = Packet(b, a, exchange.answer_payload(fws[b].graph, b, req))
    tx: list = []
    out = {"asked": len(req.timesteps), "answered": (len(response.payload) - wire.HEADER_SIZE) // wire.ITEM_SIZE}
    # answering marks messages delivered and applying stores the same numbers again: each
    # repeat does the work of the first
    for name, fw, pkt in (("answer_us", fws[b], request), ("apply_us", fws[a], response)):
        times = [timeit.timeit(lambda fw=fw, pkt=pkt: (fw._receive(pkt, tx), tx.clear()), number=calls) / calls
                 for _ in range(rounds)]
        out[name] = statistics.median(times) * 1e6
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--warmup", type=float, default=40.0, help="simulated seconds before timing (default 40)")
    ap.add_argument("--rounds", type=int, default=7, help="timeit rounds; the median is reported (default 7)")
    ap.add_argument("--calls", type=int, default=5000, help="calls per round (default 5000)")
    ap.add_argument("--seed", type=int, default=3)
    a = ap.parse_args(argv)
    r = exchange_cost(a.warmup, a.rounds, a.calls, a.seed)
    print(f"exchange, 10 robots after {a.warmup:g} s: {r['asked']} timesteps asked, {r['answered']} items "
          f"answered; answer {r['answer_us']:.2f} us, apply {r['apply_us']:.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
