"""Robot-to-robot GBP exchange over the naive wire protocol (paper, Methods; docs/design.md sections 3-4).

Requester: "here are the timesteps of all my outward factors that point at you".
Responder: (a) its beliefs of those variables, invalid where the variable is gone, and
(b) the latest messages of its own outward factors that point at the requester's
variables. Sending (b) is what *delivers* them: the responder records each as the message
last delivered, which its factor subtracts from the requester's belief next time.

The firmware works on *flat* responses (ts | invalid flag, eta_x, eta_y, lam, ...: the
wire items unpacked by one struct call, protocol.wire.decode_response_flat); the
dataclass forms (GbpResponse of WireItems) are thin wrappers for tests and tools.
"""

from __future__ import annotations

from dsa.protocol import wire
from dsa.protocol.wire import INVALID_FLAG, GbpRequest, GbpResponse

from .factor_graph import LocalGraph, Variable
from .gaussian import ONE32


def make_request(graph: LocalGraph, me: int, peer: int, seq: int) -> GbpRequest:
    return GbpRequest(me, peer, seq, graph.outward_timesteps(peer))


def _answer_flat(graph: LocalGraph, req: GbpRequest) -> tuple[int, list]:
    """(number of beliefs, flat items) answering `req`; marks the sent messages as delivered."""
    flat: list = []
    for ts in req.timesteps:
        v = graph.variables.get(ts)
        if v is not None and v.belief[2] > 0:
            ex, ey, lam = v.belief
            flat += (ts, float(ex), float(ey), float(lam))  # exact: every float32 is a float64
        else:
            flat += (ts | INVALID_FLAG, 0.0, 0.0, 0.0)
    n_beliefs = len(req.timesteps)
    for f in graph.outward_to(req.src):
        m = f.remote_computed
        if m is not None:
            flat += (f.ts, float(m[0]), float(m[1]), float(m[2]))
            f.remote_delivered = m
    return n_beliefs, flat


def answer_payload(graph: LocalGraph, me: int, req: GbpRequest) -> bytes:
    n_beliefs, flat = _answer_flat(graph, req)
    return wire.encode_response_flat(me, req.src, req.seq, n_beliefs, flat)


def answer_request(graph: LocalGraph, me: int, req: GbpRequest) -> GbpResponse:
    """The response as a dataclass (same effect on the graph as answer_payload)."""
    resp = wire.decode(answer_payload(graph, me, req))
    assert isinstance(resp, GbpResponse)
    return resp


def apply_flat(graph: LocalGraph, peer: int, n_beliefs: int, flat: tuple, eager: bool) -> None:
    """Store the peer's beliefs for our outward factors, fold its messages into our beliefs."""
    one = ONE32  # one * x: the float32 scalar of a float that holds a float32 value, exactly
    outward = graph.outward
    for k in range(0, 4 * n_beliefs, 4):
        tsf = flat[k]
        f = outward.get((peer, tsf & ~INVALID_FLAG))
        if f is None:
            continue
        if tsf & INVALID_FLAG:
            graph.remove_factor(f)  # the peer's variable is gone: the factor goes too
            continue
        f.remote_belief = (one * flat[k + 1], one * flat[k + 2], one * flat[k + 3])
        if eager:
            graph.fire(f)
    touched: dict[int, Variable] = {}
    for k in range(4 * n_beliefs, len(flat), 4):
        tsf = flat[k]
        msg = None if tsf & INVALID_FLAG else (one * flat[k + 1], one * flat[k + 2], one * flat[k + 3])
        v = graph.set_remote_message(tsf & ~INVALID_FLAG, peer, msg)
        if v is not None:
            touched[v.ts] = v
    for v in touched.values():
        graph.update_belief(v)


def apply_response(graph: LocalGraph, resp: GbpResponse, eager: bool) -> None:
    src, _, _, n_beliefs, flat = wire.decode_response_flat(wire.encode(resp))
    apply_flat(graph, src, n_beliefs, flat, eager)
