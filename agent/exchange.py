"""Robot-to-robot GBP exchange over the naive wire protocol (paper, Methods; docs/design.md sections 3-4).

Requester: "here are the timesteps of all my outward factors that point at you".
Responder: (a) its beliefs of those variables, invalid where the variable is gone, and
(b) the latest messages of its own outward factors that point at the requester's
variables. Sending (b) is what *delivers* them: the responder records each as the message
last delivered, which its factor subtracts from the requester's belief next time.

The graph does the work (agent/graph_arrays.py over arrays, tests/reference/factor_graph.py
in the reference); this module is the exchange's vocabulary. The firmware answers and applies
responses as the wire's bytes (`answer_payload`, `apply_payload`: the array graph reads and
writes the items in place); the *flat* forms (ts | invalid flag, eta_x, eta_y, lam, ...) and
the dataclasses (GbpResponse of WireItems) are for tests and tools.
"""

from __future__ import annotations

from typing import Protocol

from dsa.protocol import wire
from dsa.protocol.wire import GbpRequest, GbpResponse


class ExchangeGraph(Protocol):
    """What the exchange needs of a local graph: agent/graph_arrays.RowGraph (the firmware's)
    and the reference LocalGraph of tests/reference/ both have it."""

    def outward_timesteps(self, peer: int) -> tuple[int, ...]: ...
    def answer_payload(self, me: int, src: int, seq: int, timesteps: tuple[int, ...]) -> bytes: ...
    def answer_flat(self, src: int, timesteps: tuple[int, ...]) -> tuple[int, list]: ...
    def apply_payload(self, peer: int, n_beliefs: int, payload: bytes, eager: bool) -> None: ...
    def apply_flat(self, peer: int, n_beliefs: int, flat: tuple, eager: bool) -> None: ...


def make_request(graph: ExchangeGraph, me: int, peer: int, seq: int) -> GbpRequest:
    return GbpRequest(me, peer, seq, graph.outward_timesteps(peer))


def answer_payload(graph: ExchangeGraph, me: int, req: GbpRequest) -> bytes:
    """The GBP_RESPONSE to req, as the wire's bytes (the firmware's path)."""
    return graph.answer_payload(me, req.src, req.seq, req.timesteps)


def answer_request(graph: ExchangeGraph, me: int, req: GbpRequest) -> GbpResponse:
    """The response as a dataclass (same effect on the graph as answer_payload)."""
    resp = wire.decode(answer_payload(graph, me, req))
    assert isinstance(resp, GbpResponse)
    return resp


def apply_payload(graph: ExchangeGraph, peer: int, n_beliefs: int, payload: bytes, eager: bool) -> None:
    """Fold the peer's GBP_RESPONSE (its header checked: wire.response_header) into the graph:
    the firmware's path. A function of this module, so that tools such as bench/answer_age.py
    can wrap it."""
    graph.apply_payload(peer, n_beliefs, payload, eager)


def apply_flat(graph: ExchangeGraph, peer: int, n_beliefs: int, flat: tuple, eager: bool) -> None:
    """Store the peer's beliefs for our outward factors, fold its messages into our beliefs,
    from the response's numbers (tests and tools)."""
    graph.apply_flat(peer, n_beliefs, flat, eager)


def apply_response(graph: ExchangeGraph, resp: GbpResponse, eager: bool) -> None:
    src, _, _, n_beliefs, flat = wire.decode_response_flat(wire.encode(resp))
    graph.apply_flat(src, n_beliefs, flat, eager)
