"""The defence against robots that lie: bounded precision, robust factors and a detector.

The paper's GBP trusts every answer: a peer that claims a false belief at very high
precision, or sends a message of any precision straight into our beliefs, moves our frame as
far as it likes (docs/results.md, "Adversaries"). This module is the optional defence
(FirmwareParams.defence = "robust"): its arithmetic as kernels (agent/jit.py) that
agent/graph_kernels.py calls when the batch's parameters set the defence, so the default
firmware is the paper's, and the detector's state as two arrays of the GraphBatch
(agent/graph_arrays.py): for each robot, a slot per peer it has tested (the peer's id and
its number of tests; its score), in the order first tested, so the memory grows with the
peers a robot meets, not with the swarm. The first form,
a subclass of the object graph, is the reference under tests/reference/ that the arrays
match bit for bit.

Rules:
1. Bounded precision. The variable-to-factor message from a remote belief (b - delivered) is
   capped at 1 / sigma_remote_min^2, and a remote message at the observation factor's own
   precision 1 / sigma_position^2, which an honest peer's message never exceeds
   (alpha * lam_p < lam_f). A cap keeps the mean (eta is scaled with lam).
2. Robust observation factors and remote messages (Huber, as in Robot Web). A residual is
   tested against its innovation covariance, not the factor's alone: frames that have not
   met yet disagree by metres with beliefs of a metre's sigma, and a test on sigma_position
   alone would reject every first encounter.
   - an outward factor, when fired: r = mu_b - mu_a - z from its two variable-to-factor
     messages, var = 1/lam_f + 1/lam_a + 1/lam_b;
   - a remote message m to our variable: r = mu_m - mu_c with the cavity c = belief minus
     the peer's previous message, var = 1/lam_m + 1/lam_c.
   d^2 = |r|^2 / var is chi-square with 2 degrees of freedom for a consistent peer. The
   Huber weight w = min(1, k / d) scales the factor's precision for that firing (so both
   its messages, ours and the one it sends the peer) or the message's eta and lam.
3. The detector judges only once the robot's proxy says it has converged (elapsed > beta
   t_met_half; the firmware sets `judging`): before that, frames that have not met yet
   disagree by metres with overconfident beliefs, and honest residuals fail the gate in 25-60 %
   of the tests (measured: 10 robots, seed 1, 0-100 s), against none after 150 s. Per peer,
   score <- score + (fail - score) * max(1 / tests, 1 / memory)
   (a running mean, then an exponential one), fail = 1 when d^2 > suspicion_gate. A peer is
   *named* while its score is at least suspicion_alarm after suspicion_min_tests tests: its
   messages are dropped and our factors to it send nothing (their last messages leave our
   beliefs). The tests go on while it is named, so a peer whose answers become consistent
   again is cleared. Proof needs no judging and no patience: a message more precise than
   rule 1 allows cannot come from an honest peer, and names its sender at once, whenever.
4. float32 like the rest of the firmware. The defence's operations are counted in the paper's
   flops (OPS_ROBUST_FACTOR per factor test, OPS_ROBUST_MESSAGE per message test), so its
   cost shows in the flops figure.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel

OPS_ROBUST_FACTOR = 21
"""Factor test: two means (4), residual (4), |r|^2 (3), innovation variance (5), d^2 (1),
Huber weight (sqrt, divide, compare: 3), scaled precision (1)."""
OPS_ROBUST_MESSAGE = 24
"""Message test: cap (1), cavity (3), two means (4), residual (2), |r|^2 (3), variance (3),
d^2 (1), Huber weight (3), scaled message (3), score update (1)."""
IMPOSSIBLE_MARGIN = 1.001
"""A message above lam_f by more than this factor is impossible for an honest peer (the
float32 rounding of alpha * lam_p can pass lam_f by an ulp, never by 0.1 %)."""
REPORT_FLOOR = 0.1
"""Telemetry lists the peers whose score is at least this share of the alarm level."""


@kernel
def cap(g0, g1, g2, lam_max):
    """The Gaussian with its precision bounded by lam_max, mean kept (rule 1)."""
    if g2 <= lam_max:
        return g0, g1, g2
    s = lam_max / g2
    return g0 * s, g1 * s, lam_max


@kernel
def huber(d2, k2, k):
    """(weighted, w): Huber's IRLS weight k / d for d > k (rule 2); (False, 1) within k."""
    if d2 <= k2:
        return False, np.float32(1.0)
    return True, k / np.sqrt(np.float32(d2))


@kernel
def factor_d2(ia0, ia1, ia2, ib0, ib1, ib2, lam_f, zx, zy):
    """d^2 of an outward factor's residual mu_b - mu_a - z against its innovation variance
    1/lam_f + 1/lam_a + 1/lam_b (rule 2), from its two variable-to-factor messages."""
    one = np.float32(1.0)
    rx = ib0 / ib2 - ia0 / ia2 - zx
    ry = ib1 / ib2 - ia1 / ia2 - zy
    var = one / lam_f + one / ia2 + one / ib2
    return float((rx * rx + ry * ry) / var)


@kernel
def message_d2(m0, m1, m2, c0, c1, c2):
    """d^2 of a remote message m against the cavity c (our belief without the peer's last
    message), variance 1/lam_m + 1/lam_c (rule 2)."""
    one = np.float32(1.0)
    rx = m0 / m2 - c0 / c2
    ry = m1 / m2 - c1 / c2
    return float((rx * rx + ry * ry) / (one / m2 + one / c2))


@kernel
def slot(tests, b, peer):
    """(j, found): robot b's slot of `peer` (tests[b, j] = (peer, number of tests)), or the first
    free one (no tests yet) where it would go; (-1, False) when the row is full."""
    for j in range(tests.shape[1]):
        if tests[b, j, 1] == 0:
            return j, False
        if tests[b, j, 0] == peer:
            return j, True
    return -1, False


@kernel
def named(score, tests, b, peer, min_tests, alarm):
    """Whether robot b names `peer` now: its messages are dropped, its factors send nothing."""
    j, found = slot(tests, b, peer)
    return found and tests[b, j, 1] >= min_tests and float(score[b, j]) >= alarm


@kernel
def judge(score, tests, b, peer, fail, proof, judging, memory, min_tests, alarm):
    """Record one test of `peer` by robot b (rule 3): a failed one, if `proof`, even before
    judging starts. Whether the peer is named now. A new peer takes the row's first free
    slot (agent/graph_arrays.py makes room before every call that may test)."""
    if not (judging or proof):
        return named(score, tests, b, peer, min_tests, alarm)
    j, found = slot(tests, b, peer)
    if j < 0:  # no room: never, the callers make it first
        return False
    if not found:
        tests[b, j, 0] = peer
        score[b, j] = np.float32(0.0)
    n = tests[b, j, 1] + 1
    tests[b, j, 1] = n
    if proof:  # no honest peer sends this: named at once
        score[b, j] = np.float32(1.0)
        if n < min_tests:
            tests[b, j, 1] = min_tests
        return True
    gain = np.float32(1.0 / min(n, memory))
    s = score[b, j]
    s = s + ((np.float32(1.0) if fail else np.float32(0.0)) - s) * gain
    score[b, j] = s
    return n >= min_tests and float(s) >= alarm
