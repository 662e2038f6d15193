"""Robot-to-robot GBP exchange over the naive wire protocol (paper, Methods; DESIGN.md 3-4).

Requester: "here are the timesteps of all my outward factors that point at you".
Responder: (a) its beliefs of those variables, invalid where the variable is gone, and
(b) the latest messages of its own outward factors that point at the requester's
variables. Sending (b) is what *delivers* them: the responder records each as the message
last delivered, which its factor subtracts from the requester's belief next time.
"""

from __future__ import annotations

import numpy as np

from protocol.wire import GbpRequest, GbpResponse, WireItem

from .factor_graph import LocalGraph, Variable
from .gaussian import F32, Gaussian


def _item(ts: int, g: Gaussian) -> WireItem:
    ex, ey, lam = g.tolist()  # exact: every float32 is a float64
    return WireItem(ts, (ex, ey), lam, True)


def _gaussian(item: WireItem) -> Gaussian:
    return np.array([item.eta[0], item.eta[1], item.lam], dtype=F32)


def make_request(graph: LocalGraph, me: int, peer: int, seq: int) -> GbpRequest:
    timesteps = tuple(sorted(f.ts for f in graph.outward_to(peer)))
    return GbpRequest(src=me, dst=peer, seq=seq, timesteps=timesteps)


def answer_request(graph: LocalGraph, me: int, req: GbpRequest) -> GbpResponse:
    beliefs = []
    for ts in req.timesteps:
        v = graph.variables.get(ts)
        beliefs.append(_item(ts, v.belief) if v is not None and v.belief[2] > 0 else WireItem.invalid(ts))
    messages = []
    for f in graph.outward_to(req.src):
        if f.remote_computed is not None:
            messages.append(_item(f.ts, f.remote_computed))
            f.remote_delivered = f.remote_computed
    return GbpResponse(src=me, dst=req.src, seq=req.seq, beliefs=tuple(beliefs), messages=tuple(messages))


def apply_response(graph: LocalGraph, resp: GbpResponse, eager: bool) -> None:
    """Store the peer's beliefs for our outward factors, fold its messages into our beliefs."""
    peer = resp.src
    touched: dict[int, Variable] = {}
    for item in resp.beliefs:
        f = graph.outward.get((peer, item.ts))
        if f is None:
            continue
        if not item.valid:
            graph.remove_factor(f)  # the peer's variable is gone: the factor goes too
            continue
        f.remote_belief = _gaussian(item)
        if eager:
            graph.fire(f)
    for item in resp.messages:
        v = graph.set_remote_message(item.ts, peer, _gaussian(item) if item.valid else None)
        if v is not None:
            touched[v.ts] = v
    for v in touched.values():
        graph.update_belief(v)
