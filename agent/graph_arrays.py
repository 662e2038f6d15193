"""The local factor graphs of a batch of robots as arrays, and one robot's view of them.

`GraphBatch` owns the arrays of agent/graph_kernels.py for B robots (fixed window slots,
padded factor and remote-message slots that grow when a robot needs more) and the
parameters the kernels read. `RowGraph` is robot b's graph with the interface the firmware
and the exchange use; a lone robot is a batch of one.

The arithmetic is agent/graph_kernels.py's and agent/exchange_kernels.py's, with the defence
of agent/robust.py when the parameters set it; the object graph under tests/reference/ is the
reference they match bit for bit (tests/test_graph_arrays.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dsa.protocol import wire

from . import exchange_kernels as X
from . import graph_kernels as K
from . import jit
from . import robust as R
from .draws import BoundedDraws
from .firmware_params import FirmwareParams
from .gaussian import F32, ONE32, Gaussian
from .robust import IMPOSSIBLE_MARGIN, REPORT_FLOOR

_FACTORS0 = 16
"""Initial factor slots per robot: a window of 10 variables holds 10 odometry and prior
factors plus the outward ones; the arrays double when a robot needs more."""
_REMOTE0 = 4
"""Initial remote-message slots per variable (one per peer whose factor reaches it)."""


def _grow(a: np.ndarray, axis: int, size: int) -> np.ndarray:
    pad = [(0, 0)] * a.ndim
    pad[axis] = (0, size - a.shape[axis])
    return np.pad(a, pad)


@dataclass
class GraphBatch:
    """The graphs of `n` robots with the same parameters."""

    params: FirmwareParams
    n: int = 1
    var_ts: np.ndarray = field(init=False)
    var_bel: np.ndarray = field(init=False)
    st: np.ndarray = field(init=False)
    fac_i: np.ndarray = field(init=False)
    fac_f: np.ndarray = field(init=False)
    rem_n: np.ndarray = field(init=False)
    rem_peer: np.ndarray = field(init=False)
    rem_msg: np.ndarray = field(init=False)
    prm64: np.ndarray = field(init=False)
    prm32: np.ndarray = field(init=False)
    sus_score: np.ndarray = field(init=False)
    sus_tests: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        jit.compile_kernels()  # once per process: the compiled kernels wherever a graph is (agent/jit.py)
        p, n = self.params, self.n
        slots = p.n_window + 1  # n_window, and the new one before the prune
        self.var_ts = np.zeros((n, slots), np.int64)
        self.var_bel = np.zeros((n, slots, 3), F32)
        self.st = np.zeros((n, K.ST_COLUMNS), np.int64)
        self.fac_i = np.zeros((n, _FACTORS0, K.FAC_I_COLUMNS), np.int64)
        self.fac_f = np.zeros((n, _FACTORS0, K.FAC_F_COLUMNS), F32)
        self.rem_n = np.zeros((n, slots), np.int64)
        self.rem_peer = np.zeros((n, slots, _REMOTE0), np.int64)
        self.rem_msg = np.zeros((n, slots, _REMOTE0, 3), F32)
        prm64 = np.zeros(K.PRM64_SIZE, np.float64)
        prm64[K.P_EPS] = p.lambda_epsilon
        prm64[K.P_REL] = p.lambda_relative_epsilon
        prm64[K.P_WINDOW] = p.n_window
        prm64[K.P_FIRST_AT_CREATION] = p.first_message == "creation"
        prm64[K.P_MARGINAL] = p.reanchor == "marginal"
        prm64[K.P_HAS_STANDIN] = p.sigma_standin is not None
        prm32 = np.zeros(K.PRM32_SIZE, F32)
        prm32[K.P32_DAMP] = F32(p.r_damp)
        prm32[K.P32_KEEP] = F32(1.0) - F32(p.r_damp)
        if p.sigma_standin is not None:
            s = F32(p.sigma_standin)
            prm32[K.P32_STANDIN] = F32(1.0) / (s * s)
        prm32[K.P32_SIGMA_POSITION] = F32(p.sigma_position)
        prm32[K.P32_SIGMA_PRIOR] = F32(p.sigma_prior)
        self.robust = p.defence == "robust"
        if self.robust:  # agent/robust.py: the bounds in float32, the detector's thresholds
            one = F32(1.0)
            s, r = F32(p.sigma_position), F32(p.sigma_remote_min)
            prm32[K.P32_LAM_OBS] = one / (s * s)
            prm32[K.P32_LAM_REMOTE] = one / (r * r)
            prm32[K.P32_K] = F32(p.robust_k)
            prm64[K.P_ROBUST] = 1.0
            prm64[K.P_IMPOSSIBLE] = float(prm32[K.P32_LAM_OBS]) * IMPOSSIBLE_MARGIN
            prm64[K.P_K2] = float(p.robust_k) ** 2
            prm64[K.P_GATE] = p.suspicion_gate
            prm64[K.P_MEMORY] = p.suspicion_memory
            prm64[K.P_ALARM] = p.suspicion_alarm
            prm64[K.P_MIN_TESTS] = p.suspicion_min_tests
        self.prm64, self.prm32 = prm64, prm32
        slots = _SUSPECTS0 if self.robust else 0  # the detector's slots, one per peer tested; they grow
        self.sus_score = np.zeros((n, slots), F32)
        self.sus_tests = np.zeros((n, slots, 2), np.int64)

    # --- room (graph_kernels rule 4) ------------------------------------------------------

    def ensure_factors(self, b: int | np.ndarray, extra: int | np.ndarray) -> None:
        """Room for `extra` more factors in row b (rows b, each its own extra)."""
        need = int(self.st[b, K.NFAC]) + extra if isinstance(b, int) else int((self.st[b, K.NFAC] + extra).max())
        if need > self.fac_i.shape[1]:
            size = max(need, 2 * self.fac_i.shape[1])
            self.fac_i = _grow(self.fac_i, 1, size)
            self.fac_f = _grow(self.fac_f, 1, size)

    def ensure_remote(self, b: int, extra: int) -> None:
        need = int(self.rem_n[b].max()) + extra
        if need > self.rem_peer.shape[2]:
            size = max(need, 2 * self.rem_peer.shape[2])
            self.rem_peer = _grow(self.rem_peer, 2, size)
            self.rem_msg = _grow(self.rem_msg, 2, size)

    def ensure_suspects(self, rows: int | np.ndarray, extra: int) -> None:
        """Room in the detector's slots of `rows` for `extra` peers not tested yet (a call
        that may test takes at most one new peer per response or firing)."""
        if not self.robust or extra <= 0:
            return
        size = self.sus_tests.shape[1]
        if extra <= size:  # slots fill in order: the extra-th last free, so are the ones after it
            last = self.sus_tests[rows, size - extra, 1]
            if not (last if isinstance(rows, int) else last.any()):
                return
        size = max(2 * size, size + extra)
        self.sus_score = _grow(self.sus_score, 1, size)
        self.sus_tests = _grow(self.sus_tests, 1, size)

    def row(self, b: int) -> RowGraph:
        return RowGraph(self, b)


class RowGraph:
    """Robot b's local graph in a GraphBatch: the interface of the reference LocalGraph
    that the firmware and the exchange use.

    The counts and the newest belief are plain attributes, refreshed after each call that
    changes the row (`_sync`): the firmware reads them every tick, and changes them only
    about ten times a second. A kernel that changes rows from outside (agent/swarm.py's
    batched fires) leaves them behind until `refresh()` or the row's next change.
    """

    def __init__(self, batch: GraphBatch, b: int = 0) -> None:
        self.batch = batch
        self.b = b
        self.n_variables = 0
        self.n_factors = 0
        self.flops = 0
        """Belief updates and between-factor messages, in the paper's accounting."""
        self.damping_ops = 0
        self.newest_ts: int | None = None
        self.newest_belief: Gaussian = (F32(0.0), F32(0.0), F32(0.0))
        """The newest variable's belief, three float32 scalars: a new tuple only when it
        changed (the firmware caches its mean on it)."""
        self._version = -1
        self._sync()

    @classmethod
    def alone(cls, params: FirmwareParams) -> RowGraph:
        """A lone robot's graph: a batch of one."""
        return cls(GraphBatch(params, 1), 0)

    def refresh(self) -> None:
        """Read the counts and the newest belief again, after kernels changed the row
        outside this object (agent/swarm.py fires a tick's due robots in one call)."""
        self._sync()

    def _sync(self) -> None:
        bt, b = self.batch, self.b
        head, n_var, self.n_factors, self.flops, self.damping_ops, version = bt.st[b, :K.JUDGE].tolist()
        self.n_variables = n_var
        if version != self._version:
            self._version = version
            if n_var:
                v = (head + n_var - 1) % bt.var_ts.shape[1]
                self.newest_ts = int(bt.var_ts[b, v])
                x = bt.var_bel[b, v]
                self.newest_belief = (x[0], x[1], x[2])
            else:
                self.newest_ts = None

    # --- queries ----------------------------------------------------------------------

    def has_variable(self, ts: int) -> bool:
        bt = self.batch
        return K.find_variable(bt.var_ts, bt.st, self.b, ts) >= 0

    def has_outward(self, peer: int, ts: int) -> bool:
        bt = self.batch
        return K.find_outward(bt.st, bt.fac_i, self.b, peer, ts) >= 0

    def outward_timesteps(self, peer: int) -> tuple[int, ...]:
        bt = self.batch
        return tuple(X.outward_timesteps(bt.st, bt.fac_i, self.b, peer).tolist())

    # --- building the graph -----------------------------------------------------------

    def add_first_variable(self, ts: int) -> None:
        bt = self.batch
        bt.ensure_factors(self.b, 1)
        K.add_first_variable(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg,
                             bt.prm64, bt.prm32, self.b, ts)
        self._sync()

    def add_variable(self, ts: int, odom: tuple[float, float], odom_sigma: float) -> None:
        bt = self.batch
        bt.ensure_factors(self.b, 2)
        K.add_variable(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg,
                       bt.prm64, bt.prm32, self.b, ts, float(odom[0]), float(odom[1]), float(odom_sigma))
        self._sync()

    def add_observation(self, peer: int, z: tuple[float, float]) -> int:
        bt = self.batch
        bt.ensure_factors(self.b, 1)
        k = K.add_observation(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.prm64, bt.prm32,
                              self.b, peer, float(z[0]), float(z[1]))
        self._sync()
        return int(k)

    # --- GBP ----------------------------------------------------------------------------

    def fire_at(self, k: int) -> None:
        """Fire the k-th factor in creation order (the firmware's random pick)."""
        bt = self.batch
        bt.ensure_suspects(self.b, 1)
        K.fire(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64, bt.prm32,
               bt.sus_score, bt.sus_tests, self.b, k)
        self._sync()

    def answer_payload(self, me: int, src: int, seq: int, timesteps: tuple[int, ...]) -> bytes:
        """The GBP_RESPONSE to src's request, as the wire's bytes (agent/exchange.py): the
        kernel writes the items in place (exchange_kernels rule 1), behind the header."""
        n_beliefs = len(timesteps)
        buf, n, valid = self._answer(src, timesteps)
        if not valid:  # a belief that overflowed: the wire's own error
            return wire.encode_response_flat(me, src, seq, n_beliefs, _flat(buf, n))
        wire.check_header(me, src, seq, n_beliefs, n - n_beliefs)
        wire.HEADER.pack_into(buf, 0, wire.MessageType.GBP_RESPONSE, wire.VERSION, me, src, n_beliefs,
                              n - n_beliefs, seq)
        return bytes(memoryview(buf)[:wire.response_size(n)])

    def answer_flat(self, src: int, timesteps: tuple[int, ...]) -> tuple[int, list]:
        """(number of beliefs, flat items) answering src's request: answer_payload's items as
        numbers (ts | flag, eta_x, eta_y, lam, ...), for tests and tools."""
        buf, n, _ = self._answer(src, timesteps)
        return len(timesteps), _flat(buf, n)

    def _answer(self, src: int, timesteps: tuple[int, ...]) -> tuple[bytearray, int, bool]:
        bt, b = self.batch, self.b
        n_max = len(timesteps) + int(bt.st[b, K.NFAC])
        buf = bytearray(wire.response_size(n_max))
        words = _words(buf)
        n, valid = X.answer(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, b, src,
                            np.asarray(timesteps, np.int64), words, words.view(_VALUE))
        # marking messages delivered changes no count and no belief: nothing to _sync
        return buf, n, valid

    def apply_payload(self, peer: int, n_beliefs: int, payload: bytes, eager: bool) -> None:
        """Fold a peer's GBP_RESPONSE into the graph (agent/exchange.apply_payload), read where
        the wire has its items; its header was checked (wire.response_header). Items the wire
        refuses raise its ProtocolError and change nothing."""
        if not self._apply(peer, n_beliefs, _words(payload), eager, True):
            wire.decode_response_flat(payload)  # raises the precise error
            raise wire.ProtocolError("response items refused")  # (never: the checks are the same)

    def apply_flat(self, peer: int, n_beliefs: int, flat: tuple, eager: bool) -> None:
        """apply_payload from numbers (ts | flag, eta_x, eta_y, lam, ...), for tests and tools:
        float32 values, unchecked (hostile ones meet the graph's guards, as in the reference)."""
        n = len(flat) // 4
        words = np.empty((n, 4), _WORD)
        items = np.asarray(flat, np.float64).reshape(n, 4)
        words[:, 0] = items[:, 0].astype(np.int64)
        words.view(_VALUE)[:, 1:] = items[:, 1:]
        words.setflags(write=False)  # as a payload's bytes are: one compiled form of the kernel
        self._apply(peer, n_beliefs, words.reshape(-1), eager, False)

    def _apply(self, peer: int, n_beliefs: int, words: np.ndarray, eager: bool, check: bool) -> bool:
        bt, b = self.batch, self.b
        bt.ensure_remote(b, len(words) // 4 - n_beliefs)
        bt.ensure_suspects(b, 1)
        done = X.apply(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_peer, bt.rem_msg,
                       bt.prm64, bt.prm32, bt.sus_score, bt.sus_tests, int(b), int(peer), int(n_beliefs), words,
                       words.view(_VALUE), bool(eager), check)
        if done:
            self._sync()
        return bool(done)

    # --- the defence's detector (agent/robust.py rule 3) -----------------------------------

    @property
    def judging(self) -> bool:
        """The detector scores peers only while this is set: the firmware sets it to its proxy
        `converged` flag every tick."""
        return bool(self.batch.st[self.b, K.JUDGE])

    @judging.setter
    def judging(self, on: bool) -> None:
        self.batch.st[self.b, K.JUDGE] = on

    @property
    def suspects(self) -> dict[int, tuple[float, int]]:
        """peer -> (score in 0..1, tests) for every peer tested so far."""
        bt, b = self.batch, self.b
        used = np.flatnonzero(bt.sus_tests[b, :, 1])
        return {int(p): (float(sc), int(n)) for (p, n), sc in
                zip(bt.sus_tests[b, used].tolist(), bt.sus_score[b, used].tolist())}

    def named(self, peer: int) -> bool:
        """True while peer is suspected (its answers are not used)."""
        bt = self.batch
        return bool(R.named(bt.sus_score, bt.sus_tests, self.b, peer, int(bt.prm64[K.P_MIN_TESTS]),
                            bt.prm64[K.P_ALARM]))

    def suspicion_report(self) -> tuple[tuple[int, float], ...]:
        """(peer, score / alarm) for the peers at REPORT_FLOOR or above, by id (Telemetry):
        `suspicion_reports` for one row, in plain Python (the firmware asks every tick)."""
        bt, b = self.batch, self.b
        alarm, min_tests = float(bt.prm64[K.P_ALARM]), int(bt.prm64[K.P_MIN_TESTS])
        out = []
        for (peer, n), score in zip(bt.sus_tests[b].tolist(), bt.sus_score[b].tolist()):
            if n == 0:  # the first free slot: the rest are free too
                break
            x = score / alarm
            if x >= REPORT_FLOOR:
                out.append((peer, x if n >= min_tests else min(x, 0.99)))
        return tuple(sorted(out))

    # --- export --------------------------------------------------------------------------

    def export(self) -> dict:
        """The graph as plain JSON-able data, in the reference LocalGraph's export form."""
        self._sync()
        bt, b = self.batch, self.b

        def g(x: np.ndarray) -> dict:
            return {"eta": [float(x[0]), float(x[1])], "lam": float(x[2])}

        def opt(k: int, flag: int, col: int) -> dict | None:
            return g(bt.fac_f[b, k, col:col + 3]) if bt.fac_i[b, k, flag] else None

        V = bt.var_ts.shape[1]
        slots = [(int(bt.st[b, K.HEAD]) + k) % V for k in range(self.n_variables)]
        variables = []
        for v in slots:
            bel = bt.var_bel[b, v]
            variables.append({
                "ts": int(bt.var_ts[b, v]),
                "belief": g(bel),
                "mean": [float(bel[0] / bel[2]), float(bel[1] / bel[2])] if bel[2] > 0 else None,
                "remote_messages": [{"robot": int(bt.rem_peer[b, v, r]), **g(bt.rem_msg[b, v, r])}
                                    for r in range(int(bt.rem_n[b, v]))],
            })
        factors = []
        for k in range(self.n_factors):
            fi, ff = bt.fac_i[b, k], bt.fac_f[b, k]
            kind = int(fi[K.KIND])
            if kind == K.PRIOR:
                factors.append({"type": "prior", "ts": int(bt.var_ts[b, fi[K.A]]), "factor": g(ff[K.MA:K.MA + 3])})
                continue
            z = [float(ff[K.ZX]), float(ff[K.ZY])]
            sigma = float(ONE32 / np.sqrt(ff[K.LAMF]))
            if kind == K.ODOMETRY:
                factors.append({"type": "odometry", "ts_a": int(bt.var_ts[b, fi[K.A]]),
                                "ts_b": int(bt.var_ts[b, fi[K.B]]), "z": z, "sigma": sigma,
                                "msg_a": opt(k, K.HAS_A, K.MA), "msg_b": opt(k, K.HAS_B, K.MB)})
            else:
                factors.append({"type": "observation", "ts": int(fi[K.TS]), "peer": int(fi[K.PEER]), "z": z,
                                "sigma": sigma, "msg_a": opt(k, K.HAS_A, K.MA),
                                "remote_belief": opt(k, K.HAS_RBEL, K.RBEL),
                                "remote_computed": opt(k, K.HAS_RCOMP, K.RCOMP),
                                "remote_delivered": opt(k, K.HAS_RDEL, K.RDEL)})
        return {"variables": variables, "factors": factors}


def suspicion_reports(bt: GraphBatch, rows: np.ndarray, alarm: float, min_tests: int
                      ) -> dict[int, tuple[tuple[int, float], ...]]:
    """RowGraph.suspicion_report of each of `rows`, by index into rows where not empty, from
    the detector's arrays at once: a float32 pre-filter on the scores, then the report's own
    double arithmetic (score / alarm) on the few candidates, peers by id."""
    score = bt.sus_score[rows]
    cand_i, cand_j = np.nonzero(score >= F32(REPORT_FLOOR * alarm * (1.0 - 1e-6)))
    if not len(cand_i):
        return {}
    x = score[cand_i, cand_j].astype(np.float64) / alarm
    peer_n = bt.sus_tests[rows[cand_i], cand_j]
    out: dict[int, list[tuple[int, float]]] = {}
    for i, (peer, n), xi in zip(cand_i.tolist(), peer_n.tolist(), x.tolist()):
        if n > 0 and xi >= REPORT_FLOOR:
            out.setdefault(i, []).append((peer, xi if n >= min_tests else min(xi, 0.99)))
    return {i: tuple(sorted(v)) for i, v in out.items()}


_SUSPECTS0 = 16
"""Initial detector slots per robot: about the peers a robot meets in a run of the paper's
density; they double when a robot tests more."""
_WORD = np.dtype("<u4")
_VALUE = np.dtype("<f4")


def _words(payload: bytes | bytearray) -> np.ndarray:
    """A response's items as the kernels read and write them (exchange_kernels rule 1): the
    bytes after the header as u32 words, writable over a bytearray, read-only over bytes."""
    return np.frombuffer(payload, _WORD, offset=wire.HEADER_SIZE)


def _flat(buf: bytearray, n: int) -> list:
    words = _words(buf).reshape(-1, 4)[:n]
    flat: list = []
    for (tsf, *_), (_, *val) in zip(words.tolist(), words.view(_VALUE).tolist()):
        flat += (tsf, *val)  # exact: every float32 is a float64
    return flat


WARM_PARTS = ("graph", "exchange")
"""The two halves of `warm`, which share few kernels: a shell may compile them in two processes
at once on a cold cache (deploy/runners/warm.py), each loading what the other has cached."""


def warm(batched: bool = True, part: str | None = None) -> bool:
    """Compile (or load from numba's cache) every kernel the firmware calls, on a throwaway
    graph (agent/jit.py rule 1): the shells call it before a run starts, so no robot pays
    the compile inside a tick, and a launcher calls it before it starts agent processes, so
    they load the cache rather than all compile at once. Without numba it costs a few
    milliseconds and the kernels stay Python. `batched`: also the kernels only the batched
    step calls (agent/swarm.py; a Swarm warms them, and its own, when made), which a process
    that steps each robot's Firmware never needs: about half of a first compile. `part`: one
    of WARM_PARTS only (the graph's kernels, or the exchange's). Whether they are compiled."""
    if part not in (None, *WARM_PARTS):
        raise ValueError(f"no kernel part {part!r}: one of {', '.join(WARM_PARTS)}")
    compiled = jit.compile_kernels()
    if part in (None, "graph"):
        _warm_graph(batched)
    if part in (None, "exchange"):
        _warm_exchange(batched)
    return compiled


def _warm_graph(batched: bool) -> None:
    """The graph's kernels (variables, factors, fires), the defence's detector and the draws;
    batched: the fires and a boundary's variables and factors over rows."""
    g = RowGraph.alone(FirmwareParams(n_window=2))
    g.add_first_variable(0)
    g.fire_at(0)  # the prior: firing first, which the exchange's half needs too
    g.add_observation(1, (0.5, 0.0))
    g.add_variable(1, (0.1, 0.0), 0.05)
    g.add_variable(2, (0.1, 0.0), 0.05)  # prunes: the window of 2 is full
    g.fire_at(0)
    g.refresh()
    g.has_variable(2)
    g.has_outward(1, 2)
    d = RowGraph.alone(FirmwareParams(n_window=2, defence="robust"))  # the detector's own kernel
    d.add_first_variable(0)
    d.named(1)
    BoundedDraws(np.random.default_rng(0)).below(3)  # Firmware.step's draws (agent/draws.py `below`)
    if not batched:
        return
    bt = g.batch
    K.fire_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64, bt.prm32,
                bt.sus_score, bt.sus_tests, np.zeros(1, np.int64), np.zeros(1, np.int64))
    one = np.zeros(1, np.int64)  # a boundary's variables and observations (agent/swarm.py `_boundary`)
    bt.ensure_factors(one, 2)
    K.add_variable_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_msg, bt.prm64, bt.prm32,
                        one, 3, np.zeros(1), np.zeros(1), np.full(1, 0.05))
    bt.ensure_factors(one, 1)
    K.add_observation_each(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.prm64, bt.prm32, one, one + 2,
                           np.zeros(1), np.zeros(1))


def _warm_exchange(batched: bool) -> None:
    """The exchange's kernels: an answer and its application, as the wire's bytes and as
    numbers; batched: the radio intake and the requests over rows, first (the intake compiles
    the answer and the application as its callees, which then cost nothing more)."""
    g = RowGraph.alone(FirmwareParams(n_window=2))  # empty: the graph's kernels are the other half's
    if batched:
        bt = g.batch
        # the radio intake (agent/radio_intake.py): a request and a response, as words
        req = wire.encode(wire.GbpRequest(1, 0, 1, (2,)))
        resp = wire.encode_response_flat(0, 1, 1, 1, [2, 0.5, 0.0, 100.0])
        words = np.frombuffer(req + resp, _WORD)
        two = np.zeros(2, np.int64)
        X.intake(bt.var_ts, bt.var_bel, bt.st, bt.fac_i, bt.fac_f, bt.rem_n, bt.rem_peer, bt.rem_msg, bt.prm64,
                 bt.prm32, bt.sus_score, bt.sus_tests, np.zeros(1, np.int64), two[:1], two, two + 1, two,
                 np.array([0, len(req)], np.int64), np.array([len(req), len(resp)], np.int64), words,
                 words.view(_VALUE), False)
        one = np.zeros(1, np.int64)  # and its requests (agent/swarm.py `_ask`)
        X.requests(bt.st, bt.fac_i, one, one, one + 1, one, wire.MAX_ID)
    g.apply_payload(1, 0, g.answer_payload(0, 1, 0, (0,)), False)  # the wire's bytes, read-only
    g.apply_flat(1, 0, (2, 0.5, 0.0, 100.0), False)  # the same kernel on writable arrays
    g.outward_timesteps(1)  # a request's timesteps (agent/exchange.py make_request)
