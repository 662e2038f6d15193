"""The reference local factor graph, one Python object per variable and factor.

The firmware's graph is agent/graph_arrays.py over the kernels of agent/graph_kernels.py;
this is the form it was first written in, kept under tests/ as the reference those arrays
are checked against bit for bit (tests/test_graph_arrays.py): the same float32 operations in
the same order, readable one factor at a time.

Names follow GTSAM: the anchor is a PriorFactor; odometry and observations are
BetweenFactors with measurement model h(x_a, x_b) = x_b - x_a. A robot's graph is its own
fragment of the swarm's graph: an *outward-facing* ObservationFactor links one of our
variables to a variable that lives on another robot, identified by (robot id, timestep).

Rules of this module (docs/design.md section 3):
1. Every number is float32: a Gaussian is a tuple of three np.float32 scalars
   (agent/gaussian.py), and beliefs and messages are replaced, never mutated.
2. belief(x) = sum of every factor-to-variable message into x: local factors and the
   messages other robots' outward factors sent us (`Variable.remote`).
3. Variable-to-factor messages are never stored: the factor computes belief - (the last
   message it delivered to that variable), the paper's shortcut.
4. Factor-to-variable messages are damped, new = (1-d)*computed + d*previous, except a
   factor's first message.
5. A belief, message or variable-to-factor message that is non-finite or whose precision is
   below the guard is never used (float32 rounding of b - m leaves tiny positive precisions).
6. At most n_window variables; pruning re-anchors the new oldest (docs/decisions.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import overload

import numpy as np

from dsa.agent import gaussian as G
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.gaussian import F32, ONE32, Gaussian
from dsa.protocol import paper, wire
from dsa.protocol.wire import INVALID_FLAG


@dataclass
class OpCounter:
    """Computation in the paper's accounting (docs/design.md section 3)."""

    flops: int = 0
    """Belief updates (3 per attached factor) + between-factor messages (13 per factor update)."""
    damping_ops: int = 0
    """Damping, 9 per damped message, counted apart from the paper's figure."""


class Variable:
    """x_ts: the robot's position at the start of timestep ts [m; swarm frame]."""

    __slots__ = ("belief", "factors", "remote", "ts")

    def __init__(self, ts: int) -> None:
        self.ts = ts
        self.belief: Gaussian = G.ZERO
        self.factors: list[Factor] = []
        self.remote: dict[int, Gaussian] = {}
        """robot id -> last message from that robot's outward factor (robot, ts) to us."""

    def mean(self) -> tuple[float, float]:
        return G.mean(self.belief)


class PriorFactor:
    """Anchor: unary factor, z = (mu, sigma). Its message is the factor itself."""

    kind = "prior"
    __slots__ = ("g", "var")

    def __init__(self, var: Variable, g: Gaussian) -> None:
        self.var = var
        self.g = g

    def variables(self) -> tuple[Variable, ...]:
        return (self.var,)

    def message_to(self, v: Variable) -> Gaussian | None:
        return self.g


class BetweenFactor:
    """h(x_a, x_b) = x_b - x_a, measurement z with isotropic precision lam_f."""

    __slots__ = ("lam_f", "zx", "zy")

    def __init__(self, z: tuple[float, float], sigma: float) -> None:
        self.zx = F32(z[0])
        self.zy = F32(z[1])
        s = F32(sigma)
        self.lam_f = F32(1.0) / (s * s)

    @property
    def z(self) -> tuple[float, float]:
        return float(self.zx), float(self.zy)

    @property
    def sigma(self) -> float:
        return float(F32(1.0) / np.sqrt(self.lam_f))

    # The incoming message always passed the guard (finite lam > 0), so its precision term
    # alpha * (lam + lam * 0) is exactly alpha * lam.
    def to_b(self, inc_a: Gaussian) -> Gaussian:
        """Message to x_b given the message from x_a: mean mu_a + z, precision alpha*lam_a."""
        ex, ey, lam = inc_a
        alpha = self.lam_f / (self.lam_f + lam)
        return (alpha * (ex + lam * self.zx), alpha * (ey + lam * self.zy), alpha * lam)

    def to_a(self, inc_b: Gaussian) -> Gaussian:
        """Message to x_a given the message from x_b: mean mu_b - z, precision alpha*lam_b."""
        ex, ey, lam = inc_b
        alpha = self.lam_f / (self.lam_f + lam)
        return (alpha * (ex - lam * self.zx), alpha * (ey - lam * self.zy), alpha * lam)


class OdometryFactor(BetweenFactor):
    """x_b - x_a = p_odom over timestep a, sigma = sigma_velocity * distance travelled (floored)."""

    kind = "odometry"
    __slots__ = ("a", "b", "msg_a", "msg_b")

    def __init__(self, a: Variable, b: Variable, z: tuple[float, float], sigma: float) -> None:
        super().__init__(z, sigma)
        self.a = a
        self.b = b
        self.msg_a: Gaussian | None = None
        self.msg_b: Gaussian | None = None

    def variables(self) -> tuple[Variable, ...]:
        return (self.a, self.b)

    def message_to(self, v: Variable) -> Gaussian | None:
        return self.msg_a if v is self.a else self.msg_b


class ObservationFactor(BetweenFactor):
    """Outward-facing: x_peer,ts - x_own,ts = sensed relative position of peer, sigma_position.

    Lives on the observer, identified by (peer, ts). The remote end is not a variable of
    ours: we hold the peer's last belief of it (`remote_belief`, None until it arrives) and
    the message we last computed for it and last *delivered* to it. The variable-to-factor
    message from the remote end is remote_belief - delivered: the message the peer actually
    received and folded into that belief, not the last one we computed. Until the peer's
    belief arrives the factor sends nothing to our variable (the paper has no placeholder),
    so its first message to it, once the belief is there, is the undamped first.
    """

    kind = "observation"
    __slots__ = ("a", "msg_a", "peer", "remote_belief", "remote_computed", "remote_delivered", "ts")

    def __init__(self, a: Variable, peer: int, z: tuple[float, float], sigma: float) -> None:
        super().__init__(z, sigma)
        self.a = a
        self.peer = peer
        self.ts = a.ts
        self.msg_a: Gaussian | None = None
        self.remote_belief: Gaussian | None = None
        self.remote_computed: Gaussian | None = None
        self.remote_delivered: Gaussian | None = None

    def variables(self) -> tuple[Variable, ...]:
        return (self.a,)

    def message_to(self, v: Variable) -> Gaussian | None:
        return self.msg_a


Factor = PriorFactor | OdometryFactor | ObservationFactor
_ZERO = G.ZERO
_OPS_BELIEF = paper.OPS_BELIEF_PER_FACTOR
_INF = math.inf
_isfinite = math.isfinite
_NO_FACTORS: dict[int, ObservationFactor] = {}
"""The default of a peer without outward factors; only ever read."""


class LocalGraph:
    """The window of variables and every factor attached to them, with the GBP operations."""

    def __init__(self, params: FirmwareParams) -> None:
        self.p = params
        self.variables: dict[int, Variable] = {}
        """ts -> variable, oldest first (insertion order = ts order)."""
        self.factors: list[Factor] = []
        """Every local factor, in creation order (the random pick indexes this list)."""
        self.outward: dict[tuple[int, int], ObservationFactor] = {}
        """(peer, ts) -> outward factor."""
        self._outward_by_peer: dict[int, dict[int, ObservationFactor]] = {}
        """peer -> ts -> outward factor, in creation order: every exchange asks for one peer's."""
        self.ops = OpCounter()
        self.newest: Variable | None = None
        """The variable of the current timestep (a plain attribute: it is read every tick)."""
        self._damp = F32(params.r_damp)
        self._keep = F32(1.0) - self._damp
        self._eps = params.lambda_epsilon
        self._rel = params.lambda_relative_epsilon
        self._first_at_creation = params.first_message == "creation"
        self._lam_standin: np.float32 | None = None
        if params.sigma_standin is not None:  # the earlier spec note's placeholder, for comparison
            s = F32(params.sigma_standin)
            self._lam_standin = F32(1.0) / (s * s)

    # --- queries --------------------------------------------------------------------

    @property
    def oldest(self) -> Variable | None:
        return self.variables[next(iter(self.variables))] if self.variables else None

    def outward_to(self, peer: int) -> Iterable[ObservationFactor]:
        """The outward factors that point at `peer`, oldest first."""
        return self._outward_by_peer.get(peer, _NO_FACTORS).values()

    def outward_timesteps(self, peer: int) -> tuple[int, ...]:
        """The timesteps of the outward factors that point at `peer`, ascending."""
        return tuple(sorted(self._outward_by_peer.get(peer, _NO_FACTORS)))

    # --- the interface the firmware and the exchange use (agent/graph_arrays.RowGraph too) ---

    @property
    def n_variables(self) -> int:
        return len(self.variables)

    @property
    def n_factors(self) -> int:
        return len(self.factors)

    @property
    def flops(self) -> int:
        return self.ops.flops

    @property
    def damping_ops(self) -> int:
        return self.ops.damping_ops

    @property
    def newest_ts(self) -> int | None:
        return None if self.newest is None else self.newest.ts

    @property
    def newest_belief(self) -> Gaussian:
        assert self.newest is not None, "no variable yet"
        return self.newest.belief

    def has_variable(self, ts: int) -> bool:
        return ts in self.variables

    def has_outward(self, peer: int, ts: int) -> bool:
        return (peer, ts) in self.outward

    def fire_at(self, k: int) -> None:
        """Fire the k-th factor in creation order (the firmware's random pick)."""
        self.fire(self.factors[k])

    def answer_flat(self, src: int, timesteps: tuple[int, ...]) -> tuple[int, list]:
        """(number of beliefs, flat items) answering src's request for `timesteps`; marks the
        sent messages as delivered (agent/exchange.py)."""
        flat: list = []
        for ts in timesteps:
            v = self.variables.get(ts)
            if v is not None and v.belief[2] > 0:
                ex, ey, lam = v.belief
                flat += (ts, float(ex), float(ey), float(lam))  # exact: every float32 is a float64
            else:
                flat += (ts | INVALID_FLAG, 0.0, 0.0, 0.0)
        for f in self.outward_to(src):
            m = f.remote_computed
            if m is not None:
                flat += (f.ts, float(m[0]), float(m[1]), float(m[2]))
                f.remote_delivered = m
        return len(timesteps), flat

    def answer_payload(self, me: int, src: int, seq: int, timesteps: tuple[int, ...]) -> bytes:
        """answer_flat's response as the wire's bytes (agent/exchange.py)."""
        n_beliefs, flat = self.answer_flat(src, timesteps)
        return wire.encode_response_flat(me, src, seq, n_beliefs, flat)

    def apply_payload(self, peer: int, n_beliefs: int, payload: bytes, eager: bool) -> None:
        """apply_flat of a response's bytes (agent/exchange.py)."""
        _, _, _, _, flat = wire.decode_response_flat(payload)
        self.apply_flat(peer, n_beliefs, flat, eager)

    def apply_flat(self, peer: int, n_beliefs: int, flat: tuple, eager: bool) -> None:
        """Store the peer's beliefs for our outward factors, fold its messages into our beliefs."""
        one = ONE32  # one * x: the float32 scalar of a float that holds a float32 value, exactly
        outward = self.outward
        for k in range(0, 4 * n_beliefs, 4):
            tsf = flat[k]
            f = outward.get((peer, tsf & ~INVALID_FLAG))
            if f is None:
                continue
            if tsf & INVALID_FLAG:
                self.remove_factor(f)  # the peer's variable is gone: the factor goes too
                continue
            f.remote_belief = (one * flat[k + 1], one * flat[k + 2], one * flat[k + 3])
            if eager:
                self.fire(f)
        touched: dict[int, Variable] = {}
        for k in range(4 * n_beliefs, len(flat), 4):
            tsf = flat[k]
            msg = None if tsf & INVALID_FLAG else (one * flat[k + 1], one * flat[k + 2], one * flat[k + 3])
            v = self.set_remote_message(tsf & ~INVALID_FLAG, peer, msg)
            if v is not None:
                touched[v.ts] = v
        for v in touched.values():
            self.update_belief(v)

    # --- beliefs and messages -----------------------------------------------------------

    def update_belief(self, v: Variable) -> None:
        """belief = sum of every incoming factor-to-variable message (3 ops per message).

        The hottest loop of the firmware: each factor's message is read by its type here
        (what `message_to` returns, without a method call per factor), and the guard is
        G.is_usable's own test written out (epsilon only). Same messages, same order, same
        float32 sums.
        """
        ex, ey, lam = _ZERO
        n = 0
        for f in v.factors:
            if type(f) is ObservationFactor:
                m = f.msg_a
            elif type(f) is OdometryFactor:
                m = f.msg_a if v is f.a else f.msg_b
            elif type(f) is PriorFactor:
                m = f.g
            else:  # a subclass from elsewhere: its own message_to
                m = f.message_to(v)
            if m is not None:
                mx, my, ml = m
                ex += mx
                ey += my
                lam += ml
                n += 1
        for mx, my, ml in v.remote.values():
            ex += mx
            ey += my
            lam += ml
            n += 1
        self.ops.flops += _OPS_BELIEF * n
        # G.is_usable(acc, self._eps), inlined: reference_lam = relative = 0.0.
        lamf = float(lam)
        if lamf > self._eps and lamf > 0.0 and lamf != _INF and _isfinite(ex) and _isfinite(ey):
            v.belief = (ex, ey, lam)

    def _incoming(self, v: Variable, delivered: Gaussian | None) -> Gaussian | None:
        """Variable-to-factor message by the shortcut b - m, or None where it carries nothing."""
        b = v.belief
        inc = b if delivered is None else (b[0] - delivered[0], b[1] - delivered[1], b[2] - delivered[2])
        # G.is_usable(inc, self._eps, float(b[2]), self._rel), inlined (every firing, twice)
        lam = float(inc[2])
        if lam > self._eps and lam > self._rel * float(b[2]) and lam != _INF and _isfinite(inc[0]) \
                and _isfinite(inc[1]):
            return inc
        return None

    def _remote_incoming(self, f: ObservationFactor) -> Gaussian | None:
        if f.remote_belief is None:
            lam = self._lam_standin
            if lam is None:
                return None  # nothing from the peer yet: no message to our variable (the paper)
            # sigma_standin set: a weak stand-in until the peer's belief arrives, own belief + z.
            bx, by, bl = f.a.belief
            return (lam * (bx / bl + f.zx), lam * (by / bl + f.zy), lam)
        rb, rd = f.remote_belief, f.remote_delivered
        inc = rb if rd is None else G.sub(rb, rd)
        ok = G.is_usable(inc, self._eps, float(rb[2]), self._rel)
        return inc if ok else None

    def _damped(self, new: Gaussian, prev: Gaussian | None) -> Gaussian | None:
        lam = float(new[2])  # G.is_usable(new, self._eps), inlined
        if not (lam > self._eps and lam > 0.0 and lam != _INF and _isfinite(new[0]) and _isfinite(new[1])):
            return None
        if prev is None:
            return new  # a factor's first message is not damped
        self.ops.damping_ops += paper.OPS_DAMPING_PER_MESSAGE
        keep, damp = self._keep, self._damp
        return (keep * new[0] + damp * prev[0], keep * new[1] + damp * prev[1], keep * new[2] + damp * prev[2])

    def fire(self, f: Factor) -> None:
        """Send a factor's messages to each connected variable and update their beliefs."""
        if isinstance(f, PriorFactor):
            self.update_belief(f.var)
            return
        self.ops.flops += paper.OPS_BETWEEN_FACTOR
        if isinstance(f, OdometryFactor):
            inc_a = self._incoming(f.a, f.msg_a)
            inc_b = self._incoming(f.b, f.msg_b)
            if inc_a is not None:
                m = self._damped(f.to_b(inc_a), f.msg_b)
                if m is not None:
                    f.msg_b = m
            if inc_b is not None:
                m = self._damped(f.to_a(inc_b), f.msg_a)
                if m is not None:
                    f.msg_a = m
            self.update_belief(f.a)
            self.update_belief(f.b)
            return
        # outward-facing observation factor: x_a is ours, the other end is the peer's
        inc_a = self._incoming(f.a, f.msg_a)
        inc_b = self._remote_incoming(f)
        if inc_b is not None:
            m = self._damped(f.to_a(inc_b), f.msg_a)
            if m is not None:
                f.msg_a = m
        if inc_a is not None:
            m = self._damped(f.to_b(inc_a), f.remote_computed)
            if m is not None:
                f.remote_computed = m
        self.update_belief(f.a)

    # --- building the graph -------------------------------------------------------------

    def add_first_variable(self, ts: int) -> Variable:
        """The first variable ever: a weak prior at (0, 0), sigma_prior."""
        v = Variable(ts)
        self.variables[ts] = v
        self.newest = v
        self._add_factor(PriorFactor(v, G.from_moments(0.0, 0.0, self.p.sigma_prior)))
        self.update_belief(v)
        return v

    def add_variable(self, ts: int, odom: tuple[float, float], odom_sigma: float) -> Variable:
        """x_ts with its odometry factor from the newest variable; it gets the factor's first
        (undamped) message at once, so x_ts has a belief from its first tick."""
        prev = self.newest
        assert prev is not None and ts > prev.ts
        v = Variable(ts)
        self.variables[ts] = v
        self.newest = v
        f = OdometryFactor(prev, v, odom, odom_sigma)
        self._add_factor(f)
        inc = self._incoming(prev, None)
        if inc is not None:
            self.ops.flops += (paper.OPS_BETWEEN_FACTOR + 1) // 2  # one of the factor's two messages
            f.msg_b = self._damped(f.to_b(inc), None)
        self.update_belief(v)
        while len(self.variables) > self.p.n_window:
            self._prune_oldest()
        return v

    def add_observation(self, peer: int, z: tuple[float, float]) -> ObservationFactor | None:
        """Outward factor from our newest variable to the peer's variable of the same ts.

        With first_message 'creation' (default) its first message to the peer (our belief
        + z, undamped) is computed at once, so the peer's next request is answered with it:
        the paper's worked example has y reply with m_{f->x6} within timestep 6, and a
        message that waits for the factor to be fired at random often arrives only after
        the peer's next variable exists, where it no longer reaches the present
        (docs/convergence.md). 'fired' leaves it to the first random firing.
        """
        v = self.newest
        if v is None or (peer, v.ts) in self.outward:
            return None
        f = ObservationFactor(v, peer, z, self.p.sigma_position)
        self._add_factor(f)
        self.outward[(peer, v.ts)] = f
        self._outward_by_peer.setdefault(peer, {})[v.ts] = f
        if self._first_at_creation:
            inc = self._incoming(v, None)
            if inc is not None:
                self.ops.flops += (paper.OPS_BETWEEN_FACTOR + 1) // 2  # one of the factor's two messages
                f.remote_computed = self._damped(f.to_b(inc), None)
        return f

    def _add_factor(self, f: Factor) -> None:
        self.factors.append(f)
        for v in f.variables():
            v.factors.append(f)

    def remove_factor(self, f: Factor) -> None:
        """Remove a factor and its messages from the beliefs of its remaining variables."""
        self.factors.remove(f)
        if isinstance(f, ObservationFactor):
            self._drop_outward(f)
        for v in f.variables():
            if v.ts in self.variables:
                v.factors.remove(f)
                self.update_belief(v)

    def _drop_outward(self, f: ObservationFactor) -> None:
        self.outward.pop((f.peer, f.ts), None)
        of_peer = self._outward_by_peer.get(f.peer)
        if of_peer is not None:
            of_peer.pop(f.ts, None)
            if not of_peer:
                del self._outward_by_peer[f.peer]

    def set_remote_message(self, ts: int, peer: int, msg: Gaussian | None) -> Variable | None:
        """Store (or with None, drop) the message peer's outward factor (peer, ts) sent us."""
        v = self.variables.get(ts)
        if v is None:
            return None
        if msg is None:
            if v.remote.pop(peer, None) is None:
                return None
        elif G.is_usable(msg, self._eps):
            v.remote[peer] = msg
        else:
            return None
        return v

    # --- the window -----------------------------------------------------------------------

    def _prune_oldest(self) -> None:
        """Drop the oldest variable and every factor on it; re-anchor the new oldest.

        'marginal' (default): the new oldest variable's anchor is the sum of the messages it
        received from the dropped factors, i.e. exactly what the dropped part of the window
        told it. Its belief is unchanged and its remaining edges' stored messages stay
        consistent with it, so their next b - m is right and nothing is counted twice.
        'belief': the anchor is the variable's full current belief and the stored messages
        of its remaining edges are reset (so b - m is the whole belief); see docs/decisions.md.
        """
        old_ts = next(iter(self.variables))
        old = self.variables.pop(old_ts)
        new_oldest = self.oldest
        lost = G.ZERO
        for f in list(old.factors):
            self.factors.remove(f)
            if isinstance(f, ObservationFactor):
                self._drop_outward(f)
            for v in f.variables():
                if v is not old:
                    m = f.message_to(v)
                    if m is not None:
                        lost = G.add(lost, m)
                    v.factors.remove(f)
        if new_oldest is None:
            return
        if self.p.reanchor == "marginal":
            anchor = lost if G.is_usable(lost, self._eps) else new_oldest.belief
        else:
            anchor = new_oldest.belief
            for f in new_oldest.factors:  # its edges' messages to it: reset, so b - m is the belief
                if (isinstance(f, OdometryFactor) and f.a is new_oldest) or isinstance(f, ObservationFactor):
                    f.msg_a = None
            new_oldest.remote.clear()
        self._add_factor(PriorFactor(new_oldest, anchor))
        self.update_belief(new_oldest)

    # --- export ------------------------------------------------------------------------

    def export(self) -> dict:
        """The graph as plain JSON-able data, so a researcher can check it against a solver."""

        @overload
        def g(x: Gaussian) -> dict: ...
        @overload
        def g(x: Gaussian | None) -> dict | None: ...
        def g(x: Gaussian | None) -> dict | None:
            if x is None:
                return None
            return {"eta": [float(x[0]), float(x[1])], "lam": float(x[2])}

        variables = []
        for v in self.variables.values():
            variables.append({
                "ts": v.ts,
                "belief": g(v.belief),
                "mean": list(v.mean()) if v.belief[2] > 0 else None,
                "remote_messages": [{"robot": r, **g(m)} for r, m in v.remote.items()],
            })
        factors = []
        for f in self.factors:
            if isinstance(f, PriorFactor):
                factors.append({"type": "prior", "ts": f.var.ts, "factor": g(f.g)})
            elif isinstance(f, OdometryFactor):
                factors.append({"type": "odometry", "ts_a": f.a.ts, "ts_b": f.b.ts, "z": list(f.z),
                                "sigma": f.sigma, "msg_a": g(f.msg_a), "msg_b": g(f.msg_b)})
            else:
                factors.append({"type": "observation", "ts": f.ts, "peer": f.peer, "z": list(f.z),
                                "sigma": f.sigma, "msg_a": g(f.msg_a), "remote_belief": g(f.remote_belief),
                                "remote_computed": g(f.remote_computed),
                                "remote_delivered": g(f.remote_delivered)})
        return {"variables": variables, "factors": factors}
