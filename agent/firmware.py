"""The robot firmware: `Firmware.step(frame) -> Command`, the pure core every shell drives.

Rules (Crazyflie's kalman_core, aioquic's handle_timer(now)):
1. No I/O, no clock, no global state: the result depends only on the firmware's state, the
   frame, and the firmware's own numpy Generator seeded from (run seed, robot id). The Zenoh
   agent process, the in-process runner, the DOTS shell and the tests drive this same code.
2. Time comes in the frame (shared clock). Timesteps are ts = floor(t / t_node).
3. Radio is bytes in, bytes out, in the naive wire protocol; malformed packets are counted
   (Telemetry.protocol_errors) and dropped, never raised.
4. The behaviour is a plugin (agent/behaviours.py, BehaviourProtocol): what it returns is
   checked where it enters the firmware. An exception from it, or a velocity that is not
   finite or exceeds v_max (beyond float rounding), is a PluginError naming the behaviour,
   the robot and the tick; the shells stop the run on it. Slowness is the shells' to measure.

One tick: integrate odometry -> count met robots -> on a timestep boundary create x_ts (and
outward factors for the robots sensed now) -> answer and apply radio packets -> every
t_message (own phase): fire one random local factor, then request from one robot in range
-> behaviour -> Command.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from dsa.protocol import wire
from dsa.protocol.errors import PluginError
from dsa.protocol.frames import Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame

from . import exchange
from .behaviours import BEHAVIOURS, Senses, make_behaviour
from .draws import BoundedDraws
from .firmware_params import FirmwareParams
from .gaussian import F32, ONE32, ZERO32, sqrt32
from .graph_arrays import RowGraph
from .knowledge import KnowledgeTable

_ROBOT = ObjectKind.ROBOT
_CARRIER = ObjectKind.CARRIER
_NOTHING: frozenset[int] = frozenset()
_EMPTY: tuple = ()
_TS_EPS = 1e-9
"""floor(t / t_node + eps): t = k / 60 must land on the boundary it means despite rounding."""
_SPEED_SLACK = 1.0 + 1e-6
"""A behaviour's velocity may exceed v_max by float rounding (rule 4): up to this factor it is
scaled back to v_max, as ever; beyond it, it is a PluginError."""


class Firmware:
    def __init__(self, robot_id: int, seed: int, params: FirmwareParams | None = None,
                 graph: RowGraph | None = None) -> None:
        self.id = robot_id
        self.p = params or FirmwareParams()
        self.rng = np.random.default_rng([int(seed), int(robot_id)])
        self._draws = BoundedDraws(self.rng)
        """self.rng.integers(n), bit for bit, cheaper (agent/draws.py)."""
        # the graph over arrays: a row of a Swarm's batch, or a batch of one (with the defence if set)
        self.graph = graph if graph is not None else RowGraph.alone(self.p)
        self._robust = self.p.defence != "none"
        self.knowledge = KnowledgeTable(self.p.n_carriers)
        try:
            self.behaviour = make_behaviour(self.p, self.rng)
        except PluginError as exc:
            raise exc.at(robot=robot_id) from exc.__cause__
        self.odom_x = F32(0.0)
        self.odom_y = F32(0.0)
        """p_odom: odometry since x_ts was created [m; world-aligned axes], float32 scalars."""
        self.path = F32(0.0)
        """Distance travelled since x_ts was created [m] (odometry sigma grows with it)."""
        self.t_start: float | None = None
        self.next_message = math.inf
        self.met: set[int] = set()
        self.t_met_half: float | None = None
        self.last_request: dict[int, float] = {}
        self.seq = 0
        self.protocol_errors = 0
        self._has_carriers = self.p.n_carriers > 0
        self._sigma_v32 = F32(self.p.sigma_velocity)
        self._sigma_floor32 = F32(self.p.sigma_odometry_floor)
        self._dt_seen = math.nan
        self._dt32 = F32(0.0)
        self._belief_seen: object = None
        self._mu = (F32(0.0), F32(0.0))
        self._sigma = 0.0

    # --- the core -------------------------------------------------------------------------

    def step(self, frame: TickFrame) -> Command:
        t = frame.t
        p = self.p
        if self.t_start is None:
            self.t_start = t
            self.next_message = t + float(self.rng.uniform(0.0, p.t_message))

        # 1. odometry: p_odom = sum of v_sense dt since x_ts was created
        vx: np.float32 | float  # float32 for odometry here, the behaviour's float command in step 7
        vy: np.float32 | float
        v0, v1 = frame.v_sense
        if type(v0) is float and type(v1) is float:
            vx, vy = ONE32 * v0, ONE32 * v1
        else:  # an int or a NumPy scalar from some shell: the general cast
            vx, vy = F32(v0), F32(v1)
        if frame.dt != self._dt_seen:
            self._dt_seen, self._dt32 = frame.dt, F32(frame.dt)
        dt = self._dt32
        self.odom_x += vx * dt
        self.odom_y += vy * dt
        self.path += ONE32 * math.hypot(vx, vy) * dt

        # 2. senses
        me = self.id
        sightings = frame.sightings
        robots: list = []
        rels: tuple | list = _EMPTY
        if sightings:  # one pass: the robots in view, their positions, and who is new
            rels = []
            met = self.met
            for s in sightings:
                if s.kind == _ROBOT and s.id != me:
                    robots.append(s)
                    rels.append(s.rel)
                    if s.id not in met:
                        met.add(s.id)
                        if self.t_met_half is None and len(met) > p.n_robots / 2:
                            self.t_met_half = t - self.t_start

        # 3. timestep boundary: new variable, odometry factor, outward factors
        ts = math.floor(t / p.t_node + _TS_EPS)
        g = self.graph
        newest_ts = g.newest_ts
        boundary = False
        if newest_ts is None:
            g.add_first_variable(ts)
            self._reset_odometry()
            boundary = t - ts * p.t_node < frame.dt - _TS_EPS  # joined on a boundary tick
        elif ts > newest_ts:
            sigma = max(self._sigma_v32 * self.path, self._sigma_floor32)
            g.add_variable(ts, (float(self.odom_x), float(self.odom_y)), float(sigma))
            self._reset_odometry()
            boundary = True
        if boundary:
            for s in robots:
                g.add_observation(s.id, s.rel)

        # 4. carriers in view (DSA-KE knowledge; s_error needs it for every behaviour)
        carriers_in_view: frozenset[int] = _NOTHING
        carriers: Sequence[Sighting] = _EMPTY
        if self._has_carriers and sightings:
            carriers = [s for s in sightings if s.kind == _CARRIER]
        if carriers:
            p_robot = self._p_robot()
            # step 3 created the first variable on the first tick
            var = float(1.0 / g.newest_belief[2]) + (p.sigma_velocity * float(self.path)) ** 2
            for s in carriers:
                self.knowledge.observe(s.id, (p_robot[0] + s.rel[0], p_robot[1] + s.rel[1]),
                                       p.sigma_position ** 2 + var, t)
            carriers_in_view = frozenset([s.id for s in carriers])

        # 5. radio in
        tx: list[Packet] = []
        for pkt in frame.rx:
            self._receive(pkt, tx)

        # 6. GBP iteration and exchange, every t_message on this robot's own phase
        if t >= self.next_message:
            while self.next_message <= t:
                self.next_message += p.t_message
            n_factors = g.n_factors
            if n_factors:
                g.fire_at(self._draws.below(n_factors))
            self._request([s.id for s in robots], t, tx)

        # 7. behaviour (self._p_robot(), written out: every tick)
        b = g.newest_belief  # made at the first tick
        if b is not self._belief_seen:
            self._cache_mean(b)
        mu = self._mu
        p_robot = (float(mu[0] + self.odom_x), float(mu[1] + self.odom_y))
        converged = self.t_met_half is not None and (t - self.t_start) > p.beta * self.t_met_half
        if self._robust:  # the defence's detector judges peers from then on (agent/robust.py rule 3)
            g.judging = converged
        senses = Senses(t, p_robot, converged, frame.v_sense, tuple(rels) if robots else _EMPTY,
                        carriers_in_view, self.knowledge, frame.contact)
        try:
            vx, vy = self.behaviour.command(senses)
            if type(vx) is not float or type(vy) is not float:  # a numpy scalar: the wire carries floats
                vx, vy = float(vx), float(vy)
            speed = math.hypot(vx, vy)
        except PluginError as exc:  # another plugin it uses (a shape) failed: that one is named
            raise exc.at(self.id, frame.tick) from exc.__cause__
        except Exception as exc:  # rule 4: the plugin is named, the shell stops the run
            raise self._behaviour_error(f"raised {type(exc).__name__}: {exc}", frame.tick) from exc
        if not speed <= p.v_max:  # too fast, by rounding (scaled back) or not; or not finite (NaN fails this too)
            vx, vy = checked_velocity(vx, vy, self, frame.tick)

        # Positional, in Telemetry's field order: twelve keywords cost as much as the frame itself.
        tel = Telemetry(p_robot, self._sigma, converged, len(self.met), self.t_met_half, g.flops,
                        g.damping_ops, g.n_variables, g.n_factors, self.behaviour.state,
                        self.protocol_errors, self.knowledge.estimates() if self._has_carriers else (),
                        g.suspicion_report() if self._robust else ())
        return Command(self.id, frame.tick, (vx, vy), tuple(tx) if tx else _EMPTY, tel)

    # --- helpers --------------------------------------------------------------------------

    def _behaviour_error(self, problem: str, tick: int) -> PluginError:
        return PluginError(BEHAVIOURS.label(self.p.behaviour), problem, self.id, tick)

    def _reset_odometry(self) -> None:
        self.odom_x = self.odom_y = self.path = ZERO32

    def _p_robot(self) -> tuple[float, float]:
        """p_robot = mu(x_ts) + p_odom [m; swarm frame], float32 arithmetic."""
        b = self.graph.newest_belief  # called only after step 3 created a variable
        if b is not self._belief_seen:
            self._cache_mean(b)
        return float(self._mu[0] + self.odom_x), float(self._mu[1] + self.odom_y)

    def _cache_mean(self, b: tuple) -> None:
        """mu and sigma of the newest belief b: beliefs are replaced, never mutated, so they
        are computed once per belief, not once per tick."""
        self._belief_seen = b
        self._mu = (b[0] / b[2], b[1] / b[2])
        self._sigma = float(ONE32 / sqrt32(b[2]))

    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        return self.seq

    def _pick_peer(self, in_view: Iterable[int], t: float) -> int | None:
        """One robot in range (ids in_view) at random, not one asked within comms_dwell: the
        peer to ask now (None: no one). The batched step asks through this too."""
        dwell = self.p.comms_dwell
        candidates = sorted({j for j in in_view
                             if dwell <= 0 or t - self.last_request.get(j, -math.inf) >= dwell})
        if not candidates:
            return None
        peer = candidates[self._draws.below(len(candidates))]
        if dwell > 0:  # read only then (the batched step keeps none without it)
            self.last_request[peer] = t
        return peer

    def _request(self, in_view: Iterable[int], t: float, tx: list[Packet]) -> None:
        """Ask one robot in range (`_pick_peer`) for what our factors need of it."""
        peer = self._pick_peer(in_view, t)
        if peer is None:
            return
        seq = self._next_seq()
        req = exchange.make_request(self.graph, self.id, peer, seq)
        tx.append(Packet(self.id, peer, wire.encode(req)))
        if self._has_carriers:
            tx.append(self._knowledge_request(peer, seq))

    def _knowledge_request(self, peer: int, seq: int) -> Packet:
        """The knowledge request that goes with a GBP request to peer (same sequence number):
        our table's times. The batched step sends it through this too."""
        return Packet(self.id, peer, wire.encode(wire.KnowledgeRequest(self.id, peer, seq, self.knowledge.times())))

    def _receive(self, pkt: Packet, tx: list[Packet]) -> None:
        me = self.id
        try:
            if pkt.dst != me:
                raise wire.ProtocolError(f"packet for robot {pkt.dst}")
            if wire.peek_type(pkt.payload) is wire.MessageType.GBP_RESPONSE:
                src, dst, _, n_beliefs, _ = wire.response_header(pkt.payload)
                if dst != me or src != pkt.src:
                    raise wire.ProtocolError("header ids disagree with the radio's")
                exchange.apply_payload(self.graph, src, n_beliefs, pkt.payload, self.p.eager)  # items checked there
                return
            msg = wire.decode(pkt.payload)
            if msg.dst != me or msg.src != pkt.src:
                raise wire.ProtocolError("header ids disagree with the radio's")  # a sender claiming another's id
            if isinstance(msg, wire.GbpRequest):
                tx.append(Packet(me, msg.src, exchange.answer_payload(self.graph, me, msg)))
            elif isinstance(msg, wire.KnowledgeRequest):
                entries = self.knowledge.newer_than(msg.t_observed)
                if entries:
                    kresp = wire.KnowledgeResponse(me, msg.src, msg.seq, entries)
                    tx.append(Packet(me, msg.src, wire.encode(kresp)))
            elif isinstance(msg, wire.KnowledgeResponse):
                self.knowledge.merge(msg.entries)
        except wire.ProtocolError:
            self.protocol_errors += 1

    # --- inspection ----------------------------------------------------------------------

    def export_graph(self) -> dict:
        """This robot's local factor graph as JSON-able data (variables, factors, messages)."""
        return {"robot": self.id, **self.graph.export()}


def checked_velocity(vx: float, vy: float, fw: Firmware, tick: int) -> tuple[float, float]:
    """A behaviour's velocity (floats) checked and scaled (rule 4): over v_max by float rounding
    (up to _SPEED_SLACK) it is scaled back to v_max; non-finite or faster, it is robot fw's
    PluginError at this tick. Firmware.step and the batched step's behaviours
    (agent/behaviour_arrays.py) both judge a velocity here."""
    v_max = fw.p.v_max
    speed = math.hypot(vx, vy)
    if not speed <= v_max * _SPEED_SLACK:  # NaN fails this too
        what = "a non-finite" if not math.isfinite(speed) else \
            f"an over-speed (|v| = {speed:.6g} m/s > v_max {v_max:g})"
        raise fw._behaviour_error(f"returned {what} velocity ({vx!r}, {vy!r})", tick)
    if speed > v_max:
        return vx * v_max / speed, vy * v_max / speed
    return vx, vy
