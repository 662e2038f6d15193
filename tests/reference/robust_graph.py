"""The reference defence: agent/robust.py's rules on the reference LocalGraph.

The firmware's defence runs in agent/graph_kernels.py and agent/robust.py over arrays; this
is its first form, a LocalGraph subclass, kept under tests/ as the reference the arrays are
checked against bit for bit (tests/test_graph_arrays.py). The rules are agent/robust.py's.
"""

from __future__ import annotations

import numpy as np

from dsa.agent import gaussian as G
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.gaussian import F32, Gaussian
from dsa.agent.robust import IMPOSSIBLE_MARGIN, OPS_ROBUST_FACTOR, OPS_ROBUST_MESSAGE, REPORT_FLOOR

from .factor_graph import LocalGraph, ObservationFactor, Variable


def _cap(g: Gaussian, lam_max: np.float32) -> Gaussian:
    """The Gaussian with its precision bounded by lam_max, mean kept."""
    lam = g[2]
    if lam <= lam_max:
        return g
    s = lam_max / lam
    return (g[0] * s, g[1] * s, lam_max)


class RobustGraph(LocalGraph):
    """LocalGraph with the defence of this module's rules 1-3."""

    def __init__(self, params: FirmwareParams) -> None:
        super().__init__(params)
        one = F32(1.0)
        s = F32(params.sigma_position)
        self._lam_obs = one / (s * s)
        r = F32(params.sigma_remote_min)
        self._lam_remote_max = one / (r * r)
        self._impossible = float(self._lam_obs) * IMPOSSIBLE_MARGIN
        self._k = F32(params.robust_k)
        self._k2 = float(params.robust_k) ** 2
        self._gate = float(params.suspicion_gate)
        self._memory = int(params.suspicion_memory)
        self._alarm = float(params.suspicion_alarm)
        self._min_tests = int(params.suspicion_min_tests)
        self.suspects: dict[int, list] = {}
        """peer -> [score (np.float32 in 0..1), tests (int)]."""
        self.judging = False
        """The detector scores peers only while this is set: the firmware sets it to its proxy
        `converged` flag (rule 3)."""

    # --- the detector (rule 3) -------------------------------------------------------------

    def _test(self, peer: int, fail: bool, proof: bool = False) -> bool:
        """Record one test of peer (a failed one, if `proof`, even before judging starts);
        True if the peer is named now."""
        if not (self.judging or proof):
            return self.named(peer)
        st = self.suspects.get(peer)
        if st is None:
            st = self.suspects[peer] = [F32(0.0), 0]
        st[1] += 1
        if proof:  # no honest peer sends this: named at once
            st[0] = F32(1.0)
            st[1] = max(st[1], self._min_tests)
            return True
        gain = F32(1.0 / min(st[1], self._memory))
        st[0] = st[0] + (F32(1.0 if fail else 0.0) - st[0]) * gain
        return st[1] >= self._min_tests and float(st[0]) >= self._alarm

    def named(self, peer: int) -> bool:
        """True while peer is suspected (its answers are not used)."""
        st = self.suspects.get(peer)
        return st is not None and st[1] >= self._min_tests and float(st[0]) >= self._alarm

    def suspicion_report(self) -> tuple[tuple[int, float], ...]:
        """(peer, score / alarm) for the peers at REPORT_FLOOR or above, by id (Telemetry)."""
        out = []
        for peer in sorted(self.suspects):
            st = self.suspects[peer]
            x = float(st[0]) / self._alarm
            if x >= REPORT_FLOOR:
                out.append((peer, x if st[1] >= self._min_tests else min(x, 0.99)))
        return tuple(out)

    def _huber(self, d2: float) -> np.float32 | None:
        """Huber's IRLS weight k / d for d > k, else None (weight 1)."""
        if d2 <= self._k2:
            return None
        return self._k / np.sqrt(F32(d2))

    # --- bounded precision (rule 1) ----------------------------------------------------------

    def _remote_incoming(self, f: ObservationFactor) -> Gaussian | None:
        inc = super()._remote_incoming(f)
        if inc is None or f.remote_belief is None:
            return inc  # nothing, or the weak stand-in before the peer's belief arrives
        return _cap(inc, self._lam_remote_max)

    # --- robust factors and messages (rule 2) ---------------------------------------------

    def fire(self, f) -> None:
        if not isinstance(f, ObservationFactor) or f.remote_belief is None:
            super().fire(f)
            return
        inc_a = self._incoming(f.a, f.msg_a)
        inc_b = self._remote_incoming(f)
        if inc_a is None or inc_b is None:
            super().fire(f)
            return
        one = F32(1.0)
        rx = inc_b[0] / inc_b[2] - inc_a[0] / inc_a[2] - f.zx
        ry = inc_b[1] / inc_b[2] - inc_a[1] / inc_a[2] - f.zy
        var = one / f.lam_f + one / inc_a[2] + one / inc_b[2]
        d2 = float((rx * rx + ry * ry) / var)
        self.ops.flops += OPS_ROBUST_FACTOR
        if self._test(f.peer, not d2 <= self._gate):  # NaN fails too
            if f.msg_a is not None:  # isolated: the factor's message leaves our belief
                f.msg_a = None
                self.update_belief(f.a)
            return
        w = self._huber(d2)
        if w is None:
            super().fire(f)
            return
        lam_f = f.lam_f
        f.lam_f = lam_f * w
        try:
            super().fire(f)
        finally:
            f.lam_f = lam_f

    def set_remote_message(self, ts: int, peer: int, msg: Gaussian | None) -> Variable | None:
        if msg is not None:
            v = self.variables.get(ts)
            if v is None:
                return None
            impossible = not float(msg[2]) <= self._impossible
            msg = _cap(msg, self._lam_obs)
            old = v.remote.get(peer)
            b = v.belief
            cav = b if old is None else G.sub(b, old)
            if G.is_usable(msg, self._eps) and G.is_usable(cav, self._eps, float(b[2]), self._rel):
                one = F32(1.0)
                rx = msg[0] / msg[2] - cav[0] / cav[2]
                ry = msg[1] / msg[2] - cav[1] / cav[2]
                d2 = float((rx * rx + ry * ry) / (one / msg[2] + one / cav[2]))
                self.ops.flops += OPS_ROBUST_MESSAGE
                if self._test(peer, impossible or not d2 <= self._gate, impossible):
                    msg = None
                else:
                    w = self._huber(d2)
                    if w is not None:
                        msg = (msg[0] * w, msg[1] * w, msg[2] * w)
            elif impossible and self._test(peer, True, True):
                msg = None
        return super().set_remote_message(ts, peer, msg)
