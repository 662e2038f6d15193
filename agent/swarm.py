"""Every robot of a process in one step: the firmware's tick over arrays (`Swarm.step`).

The robots' graphs are the rows of one GraphBatch (agent/graph_arrays.py), and the
per-tick state the firmware keeps per robot (odometry, timing, who it has met, the random
walk) is an array over the robots, stepped by the compiled loops of agent/tick_kernels.py;
one call steps them all. The GBP iterations of the due robots are one kernel call too (the
fires, and each robot's draws of a factor and a peer, made on its own numpy Generator's
stream from inside the kernel: agent/draws.py), then one for the requests' encoding. What is
rare stays per robot, in each robot's own Firmware object and with its own generator: a
packet the radio kernel leaves (agent/radio_intake.py), a new leg of the walk, a carrier
sighting and its knowledge requests, a peer picked under comms_dwell, and the rare parts of
the built-in behaviours (agent/behaviour_arrays.py: a new leg, a heading in the shape, the
carrier a converged robot seeks). So the draws, their order and every float32 operation are
those of `Firmware.step`, and a robot's Commands are the same bits in a swarm of any size as
alone (tests/test_swarm.py, tests/test_swarm_behaviours.py).

Rules:
1. `Swarm.supports(params, adversaries)` says when the batched step applies: a built-in
   behaviour (DSA-RW, DSA-SF on built-in shapes, DSA-KE) and built-in adversaries, the
   project's own code, bounded in time, so no per-robot step watch is needed; with carriers
   or without, with the defence or without. The built-ins step on arrays, in every
   collision reading (agent/behaviour_arrays.py: DSA-RW is the walk alone); no behaviour
   object's `command` is called. The carrier knowledge (sightings, its messages, the
   telemetry's table) is each robot's own KnowledgeTable. The defence lives in the batch's
   arrays (agent/robust.py); an adversary's row steps as an honest robot and its responses
   are rewritten at the end of the tick by its own `forge_tx` (agent/adversaries.py rule 1).
   Elsewhere (a behaviour, shape or adversary plugin, whose every step the shells time) the
   shells step each robot's Firmware as before.
2. `step_batch` takes the world's FrameBatch and returns one CommandBatch (arrays both
   ways: protocol/batches.py); `step` takes the frames and returns the Commands, through
   the same code. Either holds what `Firmware.step` would return. The Swarm writes the
   per-robot state back into the Firmware objects when asked (`sync`), so that a run's
   result (t_met_half, the walk, export_graph) reads them as ever.
3. Arithmetic that decides bits is written as the firmware writes it: float32 operations in
   the compiled loops where it uses numpy's float32 scalars (the same IEEE operations),
   Python's math where it uses math (hypot, atan2, cos, sin: numpy's and the compiler's may
   differ in the last bit).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from dsa.protocol import shapes, wire
from dsa.protocol.batches import CommandBatch, FrameBatch, TelemetryBatch
from dsa.protocol.frames import Command, Packet, TickFrame
from dsa.protocol.packet_batch import PacketBatch
from dsa.protocol.plugins import HOME

from . import exchange, graph_arrays, radio_intake
from . import exchange_kernels as X
from . import graph_kernels as K
from . import tick_kernels as TK
from .adversaries import ADVERSARIES, Adversary, Noisy, Replay, Silent, Spoof, make_firmware, parse_kind
from .behaviour_arrays import KnowledgeSeek, ShapeFormation, WalkArrays
from .behaviours import BEHAVIOURS, DsaKE, DsaRW, DsaSF
from .draws import stream
from .firmware import _TS_EPS, Firmware
from .firmware_params import FirmwareParams
from .gaussian import F32
from .graph_arrays import GraphBatch, suspicion_reports
from .met_bits import MetBits

_NOTHING: frozenset[int] = frozenset()
BATCHED_FROM = 20
"""Swarms of this many robots or more take the batched step, in-process and in a batching agent
process (same results either way): below it the batched step's fixed cost a tick makes it as
dear as the robots' own steps or dearer (docs/decisions.md#d102)."""
BUILT_IN_ADVERSARIES = (Spoof, Noisy, Replay, Silent)
"""The adversary kinds the batched step runs: a kind must load one of these classes."""
BUILT_IN = {"rw": DsaRW, "sf": DsaSF, "ke": DsaKE}
"""The behaviours the batched step runs (rule 1), by name and by the class the name must load:
a plugin registered under another name, or one that shadows these, runs per robot."""


class Swarm:
    """The robots `ids` (same parameters, same seed) stepped as one."""

    def __init__(self, ids: Sequence[int], seed: int, params: FirmwareParams,
                 adversaries: Mapping[int, str] | None = None) -> None:
        adversaries = {i: k for i, k in (adversaries or {}).items() if i in set(ids)}
        if not self.supports(params, adversaries):
            raise ValueError("the batched step does not apply to these settings (Swarm.supports)")
        self.p = p = params
        self.ids = list(ids)
        n = len(self.ids)
        self.batch = GraphBatch(p, n)
        self.row = {rid: k for k, rid in enumerate(self.ids)}
        self._every_row = np.arange(n, dtype=np.int64)
        self._every_row_list = self._every_row.tolist()
        self._ids_array = np.array(self.ids, np.int64) if self.ids == sorted(self.ids) else None
        self.firmware: dict[int, Firmware] = {
            rid: make_firmware(rid, seed, p, adversaries.get(rid), self.batch.row(k)) for k, rid in enumerate(self.ids)}
        self._forgers = {self.row[rid] for rid in adversaries}
        """The rows of adversaries: honest steps, their responses rewritten (agent/adversaries.py rule 1)."""
        self._robust = p.defence == "robust"
        self._fw = [self.firmware[rid] for rid in self.ids]
        self.odom_x = np.zeros(n, F32)
        self.odom_y = np.zeros(n, F32)
        self.path = np.zeros(n, F32)
        self.t_start = np.full(n, math.nan)
        self.next_message = np.full(n, math.inf)
        self.t_met_half = np.full(n, math.nan)
        self.walk = WalkArrays([fw.behaviour.walk for fw in self._fw], p)  # type: ignore[attr-defined]
        """The random walk by robot (agent/behaviour_arrays.py; the built-ins' RandomWalk fields)."""
        self._compiled_walk = p.behaviour == "rw"
        """DSA-RW is the walk on arrays (sync writes it back), not the behaviour objects."""
        self._v_fast = np.full(n, p.v_fast)
        """DSA-RW's speed, by index of a tick's batch (read only)."""
        built_ins = [fw.behaviour for fw in self._fw]
        self._behaviour: ShapeFormation | KnowledgeSeek | None = None
        """DSA-SF or DSA-KE on arrays, walking on self.walk (sync writes both back)."""
        if p.behaviour == "sf":
            self._behaviour = ShapeFormation(built_ins, p)  # type: ignore[arg-type]  # DsaSF (supports)
        elif p.behaviour == "ke":
            self._behaviour = KnowledgeSeek(built_ins, p)  # type: ignore[arg-type]  # DsaKE (supports)
        self.n_met = np.array([len(fw.met) for fw in self._fw], np.int64)
        self.protocol_errors = np.array([fw.protocol_errors for fw in self._fw], np.int64)
        """Each robot's len(met) and protocol_errors, kept as they change (for the telemetry)."""
        self._started = 0
        """How many robots have had their first tick."""
        self._walk_converged = np.zeros(n, np.bool_)
        """The compiled walk's behaviour state ("converged" or "walk") of each robot that has
        stepped (its t_start is set): written into its DsaRW by sync(), not a Python store
        per robot a tick."""
        self._has_carriers = p.n_carriers > 0
        streams = [stream(fw.rng) for fw in self._fw]
        self._compiled_iteration = p.comms_dwell <= 0 and None not in streams \
            and len({s[0] for s in streams if s is not None}) <= 1
        """Step 6 is one kernel call (TK.iterate, each robot's draws in it), without comms_dwell
        (each robot's last_request); with carriers, a knowledge request rides with each GBP
        request, from the robot's own table (`_iterate`)."""
        self._fn32 = streams[0][0] if self._compiled_iteration and streams and streams[0] else 0
        self._streams = np.array([s[1] if s else 0 for s in streams], np.int64)
        """Each row's PCG64 state address (agent/draws.py rule 1: its Firmware holds the Generator)."""
        self.seq = np.array([fw.seq for fw in self._fw], np.int64)
        """Each robot's last sequence number, while step 6 is compiled (sync writes it back)."""
        self._compiled_senses = self._compiled_iteration
        """Step 2 is one kernel call (TK.meet): nothing asks for the robots in view by robot."""
        self._met = MetBits(n)
        """Each robot's met set, while step 2 is compiled (agent/met_bits.py; sync writes the sets)."""
        known = [p.n_robots - 1, *self.ids, *(j for fw in self._fw for j in fw.met)]
        if self._compiled_senses and self._met.room(min(known), max(known)):
            for r, fw in enumerate(self._fw):
                self._met.add(r, fw.met)
        else:
            self._compiled_senses = False
        self._sigma_v32, self._sigma_floor32 = F32(p.sigma_velocity), F32(p.sigma_odometry_floor)
        self._warm()

    def __setstate__(self, state: dict) -> None:
        """A copy (deepcopy, pickle) draws on its own robots' generators: their addresses anew."""
        self.__dict__.update(state)
        self._streams = np.array([s[1] if (s := stream(fw.rng)) else 0 for fw in self._fw], np.int64)

    def _warm(self) -> None:
        """Compile (or load) the batched step's kernels now, on no robots, not inside the first tick."""
        graph_arrays.warm(batched=True)  # the batched intake, requests, fires and boundary too
        warm_ticks()

    @staticmethod
    def supports(params: FirmwareParams, adversaries: Mapping[int, str]) -> bool:
        """Whether these settings run on the batched step (rule 1)."""
        if params.behaviour not in BUILT_IN:
            return False
        if any(ADVERSARIES.load(parse_kind(kind)[0]) not in BUILT_IN_ADVERSARIES for kind in adversaries.values()):
            return False  # an adversary plugin's forge needs the step watch
        if BEHAVIOURS.load(params.behaviour) is not BUILT_IN[params.behaviour]:
            return False
        # DSA-SF calls its shapes every tick: a shape plugin's code needs the step watch too
        return params.behaviour != "sf" or all(
            shapes.SHAPES.info(name).distribution == HOME for name, _ in shapes.schedule_or_default(params.shapes))

    # --- the tick -----------------------------------------------------------------------

    def step(self, frames: Sequence[TickFrame]) -> dict[int, Command]:
        """One tick of every robot with a frame (the living ones): their Commands, by id."""
        if not frames:
            return {}
        return self.step_batch(FrameBatch.from_frames(frames)).commands()

    def step_batch(self, fb: FrameBatch) -> CommandBatch:
        """`step` on a FrameBatch (protocol/batches.py): the same Commands, as one CommandBatch."""
        n = len(fb)
        p = self.p
        t, dt, tick = fb.t, fb.dt, fb.tick
        rows = self._rows_of(fb.ids)
        if rows is self._every_row:  # the whole swarm, the common case: no per-robot lists to build
            rl, fws = self._every_row_list, self._fw
        else:
            rl = rows.tolist()
            fws = [self._fw[r] for r in rl]
        if self._started < len(self._fw):  # first tick of a robot: its clock and phase, as Firmware.step
            for r in rl:
                if math.isnan(self.t_start[r]):
                    self.t_start[r] = t
                    self.next_message[r] = t + float(self._fw[r].rng.uniform(0.0, p.t_message))
                    self._started += 1

        # 1. odometry (and which robots cross a boundary, are due, end a leg: agent/tick_kernels.py)
        vx, vy = fb.v_sense[:, 0].astype(F32), fb.v_sense[:, 1].astype(F32)
        hyp = np.fromiter(map(math.hypot, vx.tolist(), vy.tolist()), float, n)
        ts = math.floor(t / p.t_node + _TS_EPS)
        flags = np.empty(n, np.int64)
        events = np.empty((3, n), np.int64)
        bt = self.batch
        n_cross, n_due, n_leg = TK.odometry(rows, vx, vy, hyp, F32(dt), t, ts, self.odom_x, self.odom_y, self.path,
                                            bt.st, bt.var_ts, self.next_message, self.walk.leg_end, flags, events)

        # 2. senses: the robots in view (ids by row, for the rows that see one), and who is new
        in_view: dict[int, list[int]] = {}  # no one reads it while step 2 is compiled
        if not (self._compiled_senses and self._meet(fb, rows, t)):
            in_view = self._sense(fb, rl, fws, t)

        # 3. timestep boundary: new variable, odometry factor, outward factors
        if n_cross:
            self._boundary(fb, rows, flags, events[0, :n_cross].tolist(), ts, t, dt, fws)

        # 4. carriers in view, into the knowledge (the rows that see one)
        carriers_in_view = self._observe(fb, rl, fws, t) if self._has_carriers and len(fb.carrier_id) else {}

        # 5. radio in, 6. GBP iteration and exchange on each robot's own phase
        answers, loose, received = radio_intake.intake(bt, fb.rx, rows, fb.ids, rl, fws, p.eager)  # by index
        for i in received:  # only a robot's own _receive counts errors
            self.protocol_errors[rl[i]] = fws[i].protocol_errors
        if not n_due:
            asked = None
        elif self._compiled_iteration:
            asked = self._iterate(fb, rows, events[1, :n_due], t)
        else:
            asked = self._exchange(events[1, :n_due].tolist(), rl, fws, in_view, t, loose)
        tx = PacketBatch.join([answers, PacketBatch.of(loose), *([asked] if asked is not None else [])])

        # 7. the estimate, the proxy and the behaviour
        p_xy = np.empty((2, n))  # rows x and y, contiguous for the kernel; p_xy.T is (n, 2)
        sigma = np.empty(n)
        converged = np.empty(n, np.bool_)
        TK.estimate(rows, bt.st, bt.var_bel, self.odom_x, self.odom_y, t, self.t_start, self.t_met_half, p.beta,
                    p_xy[0], p_xy[1], sigma, converged)
        if self._compiled_walk:
            cmd_vel = self.walk.steer(fb, rows, flags, events[2, :n_leg].tolist(), t, tick, fws, self._v_fast[:n])
            states = ["converged" if c else "walk" for c in converged.tolist()]
            self._walk_converged[rows] = converged
        else:  # DSA-SF, DSA-KE (supports: a built-in)
            assert self._behaviour is not None
            cmd_vel, states = self._behaviour.command(self.walk, fb, rows, flags, events[2, :n_leg].tolist(), p_xy,
                                                      converged, carriers_in_view, t, tick, fws)

        # Telemetry and Command as Firmware.step makes them (protocol/batches.py holds the columns)
        st = bt.st[rows]
        tables = {i: e for i, fw in enumerate(fws) if (e := fw.knowledge.estimates())} if self._has_carriers else {}
        suspicion = {}
        if self._robust:  # the detector judges from now on (Firmware.step sets it at this point too)
            bt.st[rows, K.JUDGE] = converged
            suspicion = suspicion_reports(bt, rows, float(bt.prm64[K.P_ALARM]), int(bt.prm64[K.P_MIN_TESTS]))
        if self._forgers and tx:
            tx = self._forge(tx, rl, fws, t, tick)
        tel = TelemetryBatch(self._every_row[:n], p_xy.T, sigma, converged, self.n_met[rows], self.t_met_half[rows],
                             st[:, K.FLOPS], st[:, K.DAMP], st[:, K.NVAR], st[:, K.NFAC], states,
                             self.protocol_errors[rows], tables, suspicion)
        return CommandBatch(tick, fb.ids, cmd_vel, tx, tel)

    # --- the parts ------------------------------------------------------------------------

    def _forge(self, tx: PacketBatch, rl: list[int], fws: list[Firmware], t: float, tick: int) -> PacketBatch:
        """The adversaries' packets of the tick, rewritten by their own `forge_tx`."""
        forged: dict[int, list[Packet]] = {}
        for i in tx:
            if rl[i] in self._forgers:
                forger = fws[i]
                assert isinstance(forger, Adversary)  # its row is in _forgers
                forged[i] = forger.forge_tx(tx[i], t, tick)
        if not forged:
            return tx
        honest = np.flatnonzero(~np.isin(tx.row, np.fromiter(forged, np.int64, len(forged))))
        return PacketBatch.join([tx.select(honest), PacketBatch.of(forged)])

    def _exchange(self, due: list[int], rl: list[int], fws: list[Firmware], in_view: dict[int, list[int]],
                  t: float, loose: dict[int, list[Packet]]) -> PacketBatch | None:
        """Step 6 of Firmware.step for the due robots: each fires one factor of its own pick
        (its own draws; all in one kernel call: a robot's fire touches its own row only),
        then asks one robot in view: its requests (the carriers' go with their knowledge
        requests into `loose`, by the robot's own _request)."""
        p, bt = self.p, self.batch
        due_rows = np.array([rl[i] for i in due], np.int64)
        nm = self.next_message[due_rows]
        late = nm <= t
        while late.any():  # Firmware.step's `while next_message <= t: += t_message`, element by element
            nm[late] += p.t_message
            late = nm <= t
        self.next_message[due_rows] = nm
        fire_rows, fire_k = [], []
        for i, r, nf in zip(due, due_rows.tolist(), bt.st[due_rows, K.NFAC].tolist()):
            if nf:
                fire_rows.append(r)
                fire_k.append(fws[i]._draws.below(nf))
        if fire_rows:
            fired = np.array(fire_rows, np.int64)
            bt.ensure_suspects(fired, 1)
            K.fire_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64,
                        bt.prm32, bt.sus_score, bt.sus_tests, fired, np.array(fire_k, np.int64))
            # the rows' RowGraph attributes (counts, newest belief) catch up at their next
            # change or at sync(): nothing in the batched step reads them
        if self._has_carriers:  # a knowledge request rides with each: the robot's own _request
            for i in due:
                seen = in_view.get(i)
                if seen:  # no one in view: _request asks no one and draws nothing
                    fws[i]._request(seen, t, loose.setdefault(i, []))
            return None
        asks = []
        for i in due:
            seen = in_view.get(i)
            if seen and (peer := fws[i]._pick_peer(seen, t)) is not None:
                asks.append((i, peer, fws[i]._next_seq()))
        if not asks:
            return None
        index, dst, seq = (np.array(c, np.int64) for c in zip(*asks))
        rows = np.array(rl, np.int64)[index]
        return self._ask(index, rows, np.array([fws[i].id for i in index.tolist()], np.int64), dst, seq)

    def _iterate(self, fb: FrameBatch, rows: np.ndarray, due: np.ndarray, t: float) -> PacketBatch | None:
        """Step 6 of Firmware.step for the due robots in one kernel call (TK.iterate: fires,
        draws and picks), then their requests in another (`_ask`); with carriers, each asking
        robot's knowledge request after its GBP request, as `Firmware._request` sends them."""
        bt, m = self.batch, len(due)
        bt.ensure_suspects(rows[due], 1)
        ask_i, ask_peer, ask_seq = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m, np.int64)
        n = TK.iterate(due, rows, t, self.p.t_message, self.next_message, self._fn32, self._streams,
                       _c(fb.robot_start), _c(fb.robot_id), _c(fb.ids), self.seq, bt.var_ts, bt.var_bel, bt.st, bt.fac_i,
                       bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64, bt.prm32, bt.sus_score, bt.sus_tests,
                       ask_i, ask_peer, ask_seq)
        if not n:
            return None
        index, asking, peers, seqs = ask_i[:n], rows[ask_i[:n]], ask_peer[:n], ask_seq[:n]
        asked = self._ask(index, asking, fb.ids[index], peers, seqs)
        if not self._has_carriers:
            return asked
        knowledge = {i: [self._fw[r]._knowledge_request(peer, seq)]
                     for i, r, peer, seq in zip(index.tolist(), asking.tolist(), peers.tolist(), seqs.tolist())}
        return PacketBatch.join([asked, PacketBatch.of(knowledge)])  # a robot's GBP request, then its knowledge one

    def _ask(self, index: np.ndarray, rows: np.ndarray, src: np.ndarray, dst: np.ndarray,
             seq: np.ndarray) -> PacketBatch:
        """The GBP requests of `Firmware._request` (frame index, row, from, to, sequence
        number), encoded in one kernel call (agent/exchange_kernels.py `requests`: the wire's
        bytes)."""
        bt = self.batch
        out, off, size, fits = X.requests(bt.st, bt.fac_i, rows, src, dst, seq, wire.MAX_ID)
        if not fits:
            for r, a, b, s in zip(rows.tolist(), src.tolist(), dst.tolist(), seq.tolist()):
                # the wire says what does not fit, as Firmware.step's encoding would
                wire.encode(exchange.make_request(self._fw[r].graph, a, b, s))
        return PacketBatch(index, src, dst, off, size, out.tobytes())

    def _rows_of(self, ids: np.ndarray) -> np.ndarray:
        """The swarm's rows of the robots ids (KeyError for a robot it does not hold)."""
        every = self._ids_array
        if every is not None and ids.shape == every.shape and not (ids != every).any():
            return self._every_row
        row = self.row
        return np.fromiter((row[i] for i in ids.tolist()), np.int64, len(ids))

    def _meet(self, fb: FrameBatch, rows: np.ndarray, t: float) -> bool:
        """Step 2 in one kernel call (TK.meet), room made first for an id past the bits' (rare);
        False for an id past the wire's: the robots' own sets from now on (`_sense`)."""
        args = (rows, _c(fb.robot_start), _c(fb.robot_id), _c(fb.ids))
        if TK.meet(*args, self._met.bits, self.n_met, self.t_met_half, self.t_start, t, self.p.n_robots / 2):
            return True
        if self._met.room(int(fb.robot_id.min()), int(fb.robot_id.max())):
            return bool(TK.meet(*args, self._met.bits, self.n_met, self.t_met_half, self.t_start, t, self.p.n_robots / 2))
        self._write_met()
        self._compiled_senses = False
        return False

    def _write_met(self) -> None:
        """The met bits into each robot's Firmware.met, and its t_met_half."""
        for k, (fw, met) in enumerate(zip(self._fw, self._met.sets())):
            fw.met = met
            fw.t_met_half = None if math.isnan(self.t_met_half[k]) else float(self.t_met_half[k])

    def _sense(self, fb: FrameBatch, rl: list[int], fws: list[Firmware], t: float) -> dict[int, list[int]]:
        """Step 2 of Firmware.step: every row's robots in view, by row (for the rows that see
        one); the met sets and t_met_half."""
        start = fb.robot_start
        seen = (start[1:] != start[:-1]).nonzero()[0].tolist()
        if not seen:
            return {}
        sl = start.tolist()
        ids = fb.robot_id.tolist()
        half = self.p.n_robots / 2
        out: dict[int, list[int]] = {}
        # a robot in its own view (never from the world; a frame may say so): those rows drop it
        counts = np.diff(start)
        itself = fb.robot_id == np.repeat(fb.ids, counts)
        sees_itself = set(np.repeat(np.arange(len(fb)), counts)[itself].tolist()) if itself.any() else _NOTHING
        for i in seen:
            fw = fws[i]
            met = fw.met
            v = ids[sl[i]:sl[i + 1]]
            if sees_itself and i in sees_itself:
                me = fw.id
                v = [j for j in v if j != me]
            out[i] = v
            k = len(met)
            met.update(v)
            if len(met) > k:
                r = rl[i]
                self.n_met[r] = len(met)
                if len(met) > half and math.isnan(self.t_met_half[r]):
                    self.t_met_half[r] = fw.t_met_half = t - float(self.t_start[r])
        return out

    def _boundary(self, fb: FrameBatch, rows: np.ndarray, flags: np.ndarray, crossing: list[int], ts: int,
                  t: float, dt: float, fws: list[Firmware]) -> None:
        """Step 3 of Firmware.step: x_ts and its odometry factor; outward factors on a boundary.
        A robot's first variable is its own call; the others' variables, then all the outward
        factors (each robot's in its view's order), are one kernel call each: every robot's
        arithmetic is on its own row, so the order across robots changes no bit."""
        p, bt = self.p, self.batch
        joined_on_boundary = t - ts * p.t_node < dt - _TS_EPS
        cross = np.asarray(crossing, np.int64)
        first = (flags[cross] & TK.FIRST) != 0
        for i in cross[first].tolist():
            fws[i].graph.add_first_variable(ts)
        later = cross[~first]
        if len(later):
            r = rows[later]
            sigma = np.maximum(self._sigma_v32 * self.path[r], self._sigma_floor32)  # float32, as Firmware.step
            bt.ensure_factors(r, 2)
            K.add_variable_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64,
                                bt.prm32, r, ts, self.odom_x[r].astype(float), self.odom_y[r].astype(float),
                                sigma.astype(float))
        rc = rows[cross]
        self.odom_x[rc] = 0.0
        self.odom_y[rc] = 0.0
        self.path[rc] = 0.0
        # the outward factors, of the robots on a boundary (a first variable: if it joined on one)
        observing = cross if joined_on_boundary else later
        start = fb.robot_start
        a, b = start[observing], start[observing + 1]
        counts = b - a
        if not counts.any():
            return
        flat = np.repeat(a - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
        owner = np.repeat(observing, counts)
        peers = fb.robot_id[flat]
        mine = peers != fb.ids[owner]  # a robot in its own view makes no factor (_sense)
        flat, owner, peers = flat[mine], owner[mine], peers[mine]
        if not len(flat):
            return
        obs_rows = rows[owner]
        bt.ensure_factors(rows[observing], counts)
        K.add_observation_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.prm64, bt.prm32, obs_rows,
                               peers.astype(np.int64), fb.robot_rel[flat, 0].copy(), fb.robot_rel[flat, 1].copy())

    def _observe(self, fb: FrameBatch, rl: list[int], fws: list[Firmware], t: float) -> dict[int, frozenset[int]]:
        """Step 4 of Firmware.step: each carrier sighting into the robot's knowledge, at the
        p_robot and variance of that point of the tick (step 3's new variable made, the
        radio's beliefs not yet in: read from the arrays, which a batched fire leaves ahead of
        the RowGraph). The carriers in view, by row, for the rows that see one."""
        start = fb.carrier_start
        seen = (start[1:] != start[:-1]).nonzero()[0].tolist()
        p, bt = self.p, self.batch
        slots = bt.var_ts.shape[1]
        sl, ids, rels = start.tolist(), fb.carrier_id.tolist(), fb.carrier_rel.tolist()
        out: dict[int, frozenset[int]] = {}
        for i in seen:
            r = rl[i]
            head, n_var = bt.st[r, K.HEAD], bt.st[r, K.NVAR]  # >= 1: step 3 made the first on the first tick
            b = bt.var_bel[r, (head + n_var - 1) % slots]
            b0, b1, b2 = b[0], b[1], b[2]  # float32 scalars, as RowGraph.newest_belief holds them
            px, py = float(b0 / b2 + self.odom_x[r]), float(b1 / b2 + self.odom_y[r])
            var = float(1.0 / b2) + (p.sigma_velocity * float(self.path[r])) ** 2
            kn = fws[i].knowledge
            a, e = sl[i], sl[i + 1]
            for j, (x, y) in zip(ids[a:e], rels[a:e]):
                kn.observe(j, (px + x, py + y), p.sigma_position ** 2 + var, t)
            out[i] = frozenset(ids[a:e])
        return out

    # --- rule 2 -------------------------------------------------------------------------------

    def sync(self) -> None:
        """Write the per-robot state back into the Firmware objects (their odometry, clock,
        sequence numbers, met sets, the walk and the behaviour's state), so that code reading
        a robot's Firmware after the run sees what it would. The knowledge, and DSA-KE's
        `missing`, live in the objects throughout."""
        if self._compiled_senses:
            self._write_met()
        for k, fw in enumerate(self._fw):
            fw.graph.refresh()
            fw.odom_x, fw.odom_y, fw.path = self.odom_x[k], self.odom_y[k], self.path[k]
            fw.t_start = None if math.isnan(self.t_start[k]) else float(self.t_start[k])
            fw.next_message = float(self.next_message[k])
            if self._compiled_iteration:
                fw.seq = int(self.seq[k])
            if self._behaviour is not None:
                self._behaviour.write_back(k, fw.behaviour)  # type: ignore[arg-type]  # DsaSF, DsaKE (supports)
            elif not math.isnan(self.t_start[k]):  # DSA-RW that has stepped
                fw.behaviour.state = "converged" if self._walk_converged[k] else "walk"
            self.walk.write_back(k, fw.behaviour.walk)  # type: ignore[attr-defined]  # a built-in


def _c(a: np.ndarray) -> np.ndarray:
    """A frame column as the tick kernels are compiled for (warm_ticks), C-contiguous: a strided
    one (np.nonzero's columns are) would compile them once more, inside a tick."""
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def warm_ticks() -> None:
    """Compile (or load from numba's cache) the batched step's tick kernels (agent/tick_kernels.py)
    on a throwaway batch of one, with the array types a Swarm passes them: a Swarm calls it when
    made, and a shell may call it beside the other half of a first compile (deploy/runners/warm.py)."""
    p = FirmwareParams(n_robots=2)
    bt = GraphBatch(p, 1)
    none, f32, f64 = np.empty(0, np.int64), np.empty(0, F32), np.empty(0)
    odom, times, met = np.zeros(1, F32), np.full(1, math.nan), MetBits(1)
    TK.odometry(none, f32, f32, f64, F32(0.0), 0.0, 0, odom, odom.copy(), odom.copy(), bt.st, bt.var_ts, times,
                times.copy(), none.copy(), np.empty((3, 0), np.int64))
    TK.meet(none, np.zeros(1, np.int64), none, none, met.bits, np.zeros(1, np.int64), times, times.copy(), 0.0, 1.0)
    TK.estimate(none, bt.st, bt.var_bel, odom, odom.copy(), 0.0, times, times.copy(), 1.0, f64, f64.copy(),
                f64.copy(), np.empty(0, np.bool_))
    TK.walk(none, none, 0.0, f64, f64.copy(), np.empty((0, 2)), False, 0.0, 3, 1.0, times, times.copy(), times.copy(),
            times.copy(), np.zeros(1, np.int64), f64.copy(), f64.copy(), none.copy(), f64.copy(), f64.copy())
    rng = np.random.default_rng(0)
    found = stream(rng)
    if found is not None:  # step 6 is compiled only on a stream the kernels can draw from (Swarm)
        fn32, state = found
        TK.iterate(none, none, 0.0, 1.0, times, fn32, np.array([state], np.int64), np.zeros(1, np.int64), none, none,
                   np.zeros(1, np.int64), bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg,
                   bt.prm64, bt.prm32, bt.sus_score, bt.sus_tests, none, none.copy(), none.copy())

