"""A robot's local factor graph and its GBP arithmetic, over arrays: every robot of a batch in one layout.

Names follow GTSAM: the anchor is a PriorFactor; odometry and observations are
BetweenFactors with measurement model h(x_a, x_b) = x_b - x_a. A robot's graph is its own
fragment of the swarm's graph: an *outward-facing* observation factor links one of our
variables to a variable that lives on another robot, identified by (robot id, timestep).
The GBP (docs/design.md section 3): belief(x) is the sum of every factor-to-variable message
into x, the local factors' and the ones other robots' outward factors sent us; a
variable-to-factor message is never stored but computed as belief minus the message the
factor last delivered (the paper's shortcut); factor-to-variable messages are damped,
new = (1 - d) computed + d previous, except a factor's first; a belief or message that is not
finite or whose precision is below the guard is never used; at most n_window variables, and
pruning re-anchors the new oldest (docs/decisions.md).

The state of a batch of B robots' local graphs (agent/graph_arrays.py owns the arrays):

    st[b, :]           int64   HEAD, NVAR, NFAC, FLOPS, DAMP, VERSION, JUDGE (columns below)
    var_ts[b, v]       int64   timestep of variable slot v (a ring of n_window + 1 slots:
                               the window's k-th variable, oldest first, is slot (HEAD + k) % V)
    var_bel[b, v, 3]   float32 its belief (eta_x, eta_y, lam)
    fac_i[b, k, :]     int64   the k-th factor in creation order: KIND, A, B, PEER, TS and the
                               HAS_* flags of its stored messages
    fac_f[b, k, :]     float32 its z, lam_f and messages (ZX, ZY, LAMF, MA, MB, RBEL, RCOMP, RDEL)
    rem_n[b, v]        int64   number of remote messages into variable slot v
    rem_peer[b, v, r]  int64   their senders, in insertion order (a dict's order)
    rem_msg[b, v, r, 3] float32 the messages
    sus_tests[b, j, 2] int64   the defence's detector (agent/robust.py): robot b's j-th tested
                               peer and its number of tests (0: a free slot; width 0 without
                               the defence)
    sus_score[b, j]    float32 its score

Rules (the object graph of tests/reference/factor_graph.py is the reference these match bit
for bit; tests/test_graph_arrays.py replays random operations on both):
1. Every number of a belief or message is float32, every operation one IEEE float32
   operation in the reference's order: sums run over the factors in creation order, then
   the remote messages in insertion order, so the rounding is the same.
2. A variable's factors are its robot's factors (its row's) that name its slot, in creation
   order: the reference's per-variable list is that same order (both append, both remove in
   place).
3. A prior stores its Gaussian as message MA (its message to its variable is itself).
4. The arrays have room (agent/graph_arrays.py grows them before a call that adds a factor
   or a remote message); a kernel never allocates state.
5. One robot per call (`b`): a robot's view (graph_arrays.RowGraph) calls them for its row,
   and agent/swarm.py for the rows that act this tick.
6. The defence (prm64[P_ROBUST], agent/robust.py) changes two operations only: firing an
   outward factor with the peer's belief (capped, tested, Huber-weighted or isolated) and
   taking in a remote message (capped, tested, weighted or dropped), as the reference's
   RobustGraph overrides them (tests/reference/robust_graph.py).
"""

from __future__ import annotations

import math

import numpy as np

from . import robust as R
from .jit import kernel

# st columns
HEAD, NVAR, NFAC, FLOPS, DAMP, VERSION, JUDGE = 0, 1, 2, 3, 4, 5, 6
ST_COLUMNS = 7
# fac_i columns
KIND, A, B, PEER, TS, HAS_A, HAS_B, HAS_RBEL, HAS_RCOMP, HAS_RDEL = range(10)
FAC_I_COLUMNS = 10
# fac_f columns (three-wide messages start at these)
ZX, ZY, LAMF, MA, MB, RBEL, RCOMP, RDEL = 0, 1, 2, 3, 6, 9, 12, 15
FAC_F_COLUMNS = 18
# factor kinds
PRIOR, ODOMETRY, OBSERVATION = 0, 1, 2
# prm64 (float64 parameters) and prm32 (float32 parameters)
P_EPS, P_REL, P_WINDOW, P_FIRST_AT_CREATION, P_MARGINAL, P_HAS_STANDIN = range(6)
P_ROBUST, P_GATE, P_K2, P_ALARM, P_IMPOSSIBLE, P_MEMORY, P_MIN_TESTS = range(6, 13)
PRM64_SIZE = 13
P32_DAMP, P32_KEEP, P32_STANDIN, P32_SIGMA_POSITION, P32_SIGMA_PRIOR = range(5)
P32_LAM_OBS, P32_LAM_REMOTE, P32_K = range(5, 8)
PRM32_SIZE = 8

INVALID_FLAG = 0x8000_0000
"""protocol.wire.INVALID_FLAG (agent/ may import protocol/; a literal keeps kernels standalone)."""
OPS_BELIEF_PER_FACTOR = 3
OPS_BETWEEN_FACTOR = 13
OPS_DAMPING_PER_MESSAGE = 9
_HALF_BETWEEN = (OPS_BETWEEN_FACTOR + 1) // 2
_INF = math.inf
_I, _B = np.int64, np.bool_
"""A constant one kernel passes to another goes as _I(c) or _B(c) (agent/jit.py rule 7)."""


@kernel
def _usable(g0, g1, g2, eps, floor):
    """The guard of agent/gaussian.is_usable: lam above eps and above `floor`, finite."""
    lam = float(g2)
    return lam > eps and lam > floor and lam != _INF and math.isfinite(g0) and math.isfinite(g1)


@kernel
def ring_slot(var_ts, st, b, k):
    """Slot of the window's k-th variable (0 = oldest)."""
    return (st[b, HEAD] + k) % var_ts.shape[1]


@kernel
def newest(var_ts, st, b):
    """Slot of the newest variable, -1 when there is none."""
    if st[b, NVAR] == 0:
        return -1
    return (st[b, HEAD] + st[b, NVAR] - 1) % var_ts.shape[1]


@kernel
def find_variable(var_ts, st, b, ts):
    """Slot of the live variable of timestep ts, -1 when it is not in the window."""
    V = var_ts.shape[1]
    for k in range(st[b, NVAR]):
        v = (st[b, HEAD] + k) % V
        if var_ts[b, v] == ts:
            return v
    return -1


@kernel
def find_outward(st, fac_i, b, peer, ts):
    """Index of the outward factor (peer, ts), -1 when there is none."""
    for k in range(st[b, NFAC]):
        if fac_i[b, k, KIND] == OBSERVATION and fac_i[b, k, PEER] == peer and fac_i[b, k, TS] == ts:
            return k
    return -1


@kernel
def update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, v):
    """belief = sum of every incoming factor-to-variable message (3 ops per message)."""
    ex = np.float32(0.0)
    ey = np.float32(0.0)
    lam = np.float32(0.0)
    n = 0
    for k in range(st[b, NFAC]):
        kind = fac_i[b, k, KIND]
        col = -1
        if kind == ODOMETRY:
            if fac_i[b, k, A] == v:
                col = MA if fac_i[b, k, HAS_A] else -1
            elif fac_i[b, k, B] == v:
                col = MB if fac_i[b, k, HAS_B] else -1
        elif fac_i[b, k, A] == v and (kind == PRIOR or fac_i[b, k, HAS_A]):  # one variable
            col = MA
        if col >= 0:
            ex += fac_f[b, k, col]
            ey += fac_f[b, k, col + 1]
            lam += fac_f[b, k, col + 2]
            n += 1
    for r in range(rem_n[b, v]):
        ex += rem_msg[b, v, r, 0]
        ey += rem_msg[b, v, r, 1]
        lam += rem_msg[b, v, r, 2]
        n += 1
    st[b, FLOPS] += OPS_BELIEF_PER_FACTOR * n
    if _usable(ex, ey, lam, prm64[P_EPS], 0.0):
        var_bel[b, v, 0] = ex
        var_bel[b, v, 1] = ey
        var_bel[b, v, 2] = lam
        if v == newest(var_ts, st, b):
            st[b, VERSION] += 1


@kernel
def _incoming(var_bel, prm64, b, v, has_d, d0, d1, d2):
    """Variable-to-factor message by the shortcut belief - delivered: (usable, eta_x, eta_y, lam)."""
    b0 = var_bel[b, v, 0]
    b1 = var_bel[b, v, 1]
    b2 = var_bel[b, v, 2]
    if has_d:
        i0, i1, i2 = b0 - d0, b1 - d1, b2 - d2
    else:
        i0, i1, i2 = b0, b1, b2
    return _usable(i0, i1, i2, prm64[P_EPS], prm64[P_REL] * float(b2)), i0, i1, i2


@kernel
def _damped(st, prm64, prm32, b, n0, n1, n2, has_prev, p0, p1, p2):
    """new = (1-d)*computed + d*previous, undamped for a factor's first message."""
    if not _usable(n0, n1, n2, prm64[P_EPS], 0.0):
        return False, n0, n1, n2
    if not has_prev:
        return True, n0, n1, n2
    st[b, DAMP] += OPS_DAMPING_PER_MESSAGE
    keep = prm32[P32_KEEP]
    damp = prm32[P32_DAMP]
    return True, keep * n0 + damp * p0, keep * n1 + damp * p1, keep * n2 + damp * p2


@kernel
def _to_b(lam_f, zx, zy, e0, e1, lam):
    """Message to x_b given the message from x_a: mean mu_a + z, precision alpha * lam_a."""
    alpha = lam_f / (lam_f + lam)
    return alpha * (e0 + lam * zx), alpha * (e1 + lam * zy), alpha * lam


@kernel
def _to_a(lam_f, zx, zy, e0, e1, lam):
    """Message to x_a given the message from x_b: mean mu_b - z, precision alpha * lam_b."""
    alpha = lam_f / (lam_f + lam)
    return alpha * (e0 - lam * zx), alpha * (e1 - lam * zy), alpha * lam


@kernel
def _remote_incoming(var_bel, fac_i, fac_f, prm64, prm32, b, k):
    """The message from the peer's end of outward factor k: its belief minus what we delivered."""
    if not fac_i[b, k, HAS_RBEL]:
        if not prm64[P_HAS_STANDIN]:
            z = np.float32(0.0)
            return False, z, z, z
        lam = prm32[P32_STANDIN]
        a = fac_i[b, k, A]
        bx, by, bl = var_bel[b, a, 0], var_bel[b, a, 1], var_bel[b, a, 2]
        return True, lam * (bx / bl + fac_f[b, k, ZX]), lam * (by / bl + fac_f[b, k, ZY]), lam
    r0, r1, r2 = fac_f[b, k, RBEL], fac_f[b, k, RBEL + 1], fac_f[b, k, RBEL + 2]
    if fac_i[b, k, HAS_RDEL]:
        i0, i1, i2 = r0 - fac_f[b, k, RDEL], r1 - fac_f[b, k, RDEL + 1], r2 - fac_f[b, k, RDEL + 2]
    else:
        i0, i1, i2 = r0, r1, r2
    return _usable(i0, i1, i2, prm64[P_EPS], prm64[P_REL] * float(r2)), i0, i1, i2


@kernel
def _store(fac_i, fac_f, b, k, col, flag, m0, m1, m2):
    fac_f[b, k, col] = m0
    fac_f[b, k, col + 1] = m1
    fac_f[b, k, col + 2] = m2
    fac_i[b, k, flag] = 1


@kernel
def fire(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, b, k):
    """Send factor k's messages to each connected variable and update their beliefs."""
    kind = fac_i[b, k, KIND]
    a = fac_i[b, k, A]
    if kind == PRIOR:
        update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, a)
        return
    lam_f, zx, zy = fac_f[b, k, LAMF], fac_f[b, k, ZX], fac_f[b, k, ZY]
    ma0, ma1, ma2 = fac_f[b, k, MA], fac_f[b, k, MA + 1], fac_f[b, k, MA + 2]
    has_a = fac_i[b, k, HAS_A] != 0
    if kind == ODOMETRY:
        st[b, FLOPS] += OPS_BETWEEN_FACTOR
        v_b = fac_i[b, k, B]
        mb0, mb1, mb2 = fac_f[b, k, MB], fac_f[b, k, MB + 1], fac_f[b, k, MB + 2]
        has_b = fac_i[b, k, HAS_B] != 0
        ok_a, ia0, ia1, ia2 = _incoming(var_bel, prm64, b, a, has_a, ma0, ma1, ma2)
        ok_b, ib0, ib1, ib2 = _incoming(var_bel, prm64, b, v_b, has_b, mb0, mb1, mb2)
        if ok_a:
            t0, t1, t2 = _to_b(lam_f, zx, zy, ia0, ia1, ia2)
            ok, m0, m1, m2 = _damped(st, prm64, prm32, b, t0, t1, t2, has_b, mb0, mb1, mb2)
            if ok:
                _store(fac_i, fac_f, b, k, _I(MB), _I(HAS_B), m0, m1, m2)
        if ok_b:
            t0, t1, t2 = _to_a(lam_f, zx, zy, ib0, ib1, ib2)
            ok, m0, m1, m2 = _damped(st, prm64, prm32, b, t0, t1, t2, has_a, ma0, ma1, ma2)
            if ok:
                _store(fac_i, fac_f, b, k, _I(MA), _I(HAS_A), m0, m1, m2)
        update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, a)
        update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, v_b)
        return
    # outward-facing observation factor: x_a is ours, the other end is the peer's
    ok_a, ia0, ia1, ia2 = _incoming(var_bel, prm64, b, a, has_a, ma0, ma1, ma2)
    ok_b, ib0, ib1, ib2 = _remote_incoming(var_bel, fac_i, fac_f, prm64, prm32, b, k)
    if prm64[P_ROBUST] != 0.0 and fac_i[b, k, HAS_RBEL]:  # the defence (rule 6): not with the stand-in
        if ok_b:
            ib0, ib1, ib2 = R.cap(ib0, ib1, ib2, prm32[P32_LAM_REMOTE])
        if ok_a and ok_b:
            d2 = R.factor_d2(ia0, ia1, ia2, ib0, ib1, ib2, lam_f, zx, zy)
            st[b, FLOPS] += R.OPS_ROBUST_FACTOR
            if R.judge(sus_score, sus_tests, b, fac_i[b, k, PEER], not d2 <= prm64[P_GATE], _B(False),
                       st[b, JUDGE] != 0, int(prm64[P_MEMORY]), int(prm64[P_MIN_TESTS]), prm64[P_ALARM]):
                if has_a:  # isolated: the factor's message leaves our belief
                    fac_i[b, k, HAS_A] = 0
                    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, a)
                return
            weighted, w = R.huber(d2, prm64[P_K2], prm32[P32_K])
            if weighted:
                lam_f = lam_f * w
    st[b, FLOPS] += OPS_BETWEEN_FACTOR
    if ok_b:
        t0, t1, t2 = _to_a(lam_f, zx, zy, ib0, ib1, ib2)
        ok, m0, m1, m2 = _damped(st, prm64, prm32, b, t0, t1, t2, has_a, ma0, ma1, ma2)
        if ok:
            _store(fac_i, fac_f, b, k, _I(MA), _I(HAS_A), m0, m1, m2)
    if ok_a:
        has_c = fac_i[b, k, HAS_RCOMP] != 0
        c0, c1, c2 = fac_f[b, k, RCOMP], fac_f[b, k, RCOMP + 1], fac_f[b, k, RCOMP + 2]
        t0, t1, t2 = _to_b(lam_f, zx, zy, ia0, ia1, ia2)
        ok, m0, m1, m2 = _damped(st, prm64, prm32, b, t0, t1, t2, has_c, c0, c1, c2)
        if ok:
            _store(fac_i, fac_f, b, k, _I(RCOMP), _I(HAS_RCOMP), m0, m1, m2)
    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, a)




@kernel
def fire_each(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, rows, ks):
    """`fire` for robot rows[j]'s factor ks[j], for every j: a tick's due robots in one call."""
    for j in range(len(rows)):
        fire(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, rows[j], ks[j])

@kernel
def _move_factor(fac_i, fac_f, b, dst, src):
    """Factor src's fields into place dst (loops, not slices: less for the compiler)."""
    for c in range(fac_i.shape[2]):
        fac_i[b, dst, c] = fac_i[b, src, c]
    for c in range(fac_f.shape[2]):
        fac_f[b, dst, c] = fac_f[b, src, c]

@kernel
def _append_factor(st, fac_i, fac_f, b, kind, a, v_b, peer, ts):
    """A new factor at the end of the creation order, every message empty: its index."""
    k = st[b, NFAC]
    for c in range(fac_i.shape[2]):
        fac_i[b, k, c] = 0
    for c in range(fac_f.shape[2]):
        fac_f[b, k, c] = 0.0
    fac_i[b, k, KIND] = kind
    fac_i[b, k, A] = a
    fac_i[b, k, B] = v_b
    fac_i[b, k, PEER] = peer
    fac_i[b, k, TS] = ts
    st[b, NFAC] = k + 1
    return k


@kernel
def _set_between(fac_f, b, k, zx, zy, sigma):
    """z and lam_f = 1 / sigma^2 of a BetweenFactor, in float32 as the reference's __init__."""
    fac_f[b, k, ZX] = np.float32(zx)
    fac_f[b, k, ZY] = np.float32(zy)
    s = np.float32(sigma)
    fac_f[b, k, LAMF] = np.float32(1.0) / (s * s)


@kernel
def _new_variable(var_ts, var_bel, st, rem_n, b, ts):
    v = (st[b, HEAD] + st[b, NVAR]) % var_ts.shape[1]
    var_ts[b, v] = ts
    for c in range(3):
        var_bel[b, v, c] = 0.0
    rem_n[b, v] = 0
    st[b, NVAR] += 1
    st[b, VERSION] += 1
    return v


@kernel
def add_first_variable(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, b, ts):
    """The first variable ever: a weak prior at (0, 0), sigma_prior."""
    v = _new_variable(var_ts, var_bel, st, rem_n, b, ts)
    k = _append_factor(st, fac_i, fac_f, b, _I(PRIOR), v, _I(-1), _I(-1), ts)
    s = prm32[P32_SIGMA_PRIOR]
    lam = np.float32(1.0) / (s * s)
    zero = np.float32(0.0)
    _store(fac_i, fac_f, b, k, _I(MA), _I(HAS_A), lam * zero, lam * zero, lam)
    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, v)
    return v


@kernel
def _remove_factor_at(st, fac_i, fac_f, b, k):
    """Drop factor k from the creation order (the later ones move up one place)."""
    n = st[b, NFAC]
    for j in range(k, n - 1):
        _move_factor(fac_i, fac_f, b, j, j + 1)
    st[b, NFAC] = n - 1


@kernel
def remove_factor(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, k):
    """Remove factor k and its messages from the beliefs of its variables."""
    kind = fac_i[b, k, KIND]
    a = fac_i[b, k, A]
    v_b = fac_i[b, k, B]
    _remove_factor_at(st, fac_i, fac_f, b, k)
    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, a)
    if kind == ODOMETRY:
        update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, v_b)


@kernel
def _prune_oldest(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, b):
    """Drop the oldest variable and every factor on it; re-anchor the new oldest
    ('marginal': the new oldest's anchor is the sum of the messages it received from the dropped
    factors, so its belief is unchanged; 'belief': its whole belief, its edges' messages reset)."""
    V = var_ts.shape[1]
    old = st[b, HEAD]
    st[b, HEAD] = (old + 1) % V
    st[b, NVAR] -= 1
    l0 = np.float32(0.0)
    l1 = np.float32(0.0)
    l2 = np.float32(0.0)
    j = _I(0)  # not a bare 0 (agent/jit.py rule 7)
    for k in range(st[b, NFAC]):
        kind = fac_i[b, k, KIND]
        a = fac_i[b, k, A]
        on_old = a == old or (kind == ODOMETRY and fac_i[b, k, B] == old)
        if on_old:
            if kind == ODOMETRY:  # the message to its other variable is what the window loses
                if a == old:
                    if fac_i[b, k, HAS_B]:
                        l0 += fac_f[b, k, MB]
                        l1 += fac_f[b, k, MB + 1]
                        l2 += fac_f[b, k, MB + 2]
                elif fac_i[b, k, HAS_A]:
                    l0 += fac_f[b, k, MA]
                    l1 += fac_f[b, k, MA + 1]
                    l2 += fac_f[b, k, MA + 2]
            continue
        if j != k:
            _move_factor(fac_i, fac_f, b, j, k)
        j += 1
    st[b, NFAC] = j
    rem_n[b, old] = 0
    if st[b, NVAR] == 0:
        return
    nv = st[b, HEAD]
    if prm64[P_MARGINAL] and _usable(l0, l1, l2, prm64[P_EPS], 0.0):
        g0, g1, g2 = l0, l1, l2
    else:
        g0, g1, g2 = var_bel[b, nv, 0], var_bel[b, nv, 1], var_bel[b, nv, 2]
        if not prm64[P_MARGINAL]:  # 'belief': its edges' messages to it are reset
            for k in range(st[b, NFAC]):
                kind = fac_i[b, k, KIND]
                if fac_i[b, k, A] == nv and kind != PRIOR:  # an odometry factor's x_a, or an observation
                    fac_i[b, k, HAS_A] = 0
            rem_n[b, nv] = 0
    k = _append_factor(st, fac_i, fac_f, b, _I(PRIOR), nv, _I(-1), _I(-1), var_ts[b, nv])
    _store(fac_i, fac_f, b, k, _I(MA), _I(HAS_A), g0, g1, g2)
    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, nv)


@kernel
def _first_message_to_b(var_bel, st, fac_i, fac_f, prm64, prm32, b, k, a, col, flag):
    """A new factor k's first (undamped) message to its x_b end, from x_a = slot a's whole
    belief, stored at col (one of the factor's two messages: half its flops)."""
    z = np.float32(0.0)
    ok, i0, i1, i2 = _incoming(var_bel, prm64, b, a, _B(False), z, z, z)
    if ok:
        st[b, FLOPS] += _HALF_BETWEEN
        t0, t1, t2 = _to_b(fac_f[b, k, LAMF], fac_f[b, k, ZX], fac_f[b, k, ZY], i0, i1, i2)
        ok, m0, m1, m2 = _damped(st, prm64, prm32, b, t0, t1, t2, _B(False), z, z, z)
        if ok:
            _store(fac_i, fac_f, b, k, col, flag, m0, m1, m2)


@kernel
def add_variable(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, b, ts, ox, oy, sigma):
    """x_ts with its odometry factor from the newest variable; it gets the factor's first
    (undamped) message at once; the window is then pruned to n_window."""
    prev = newest(var_ts, st, b)
    v = _new_variable(var_ts, var_bel, st, rem_n, b, ts)
    k = _append_factor(st, fac_i, fac_f, b, _I(ODOMETRY), prev, v, _I(-1), var_ts[b, prev])
    _set_between(fac_f, b, k, ox, oy, sigma)
    _first_message_to_b(var_bel, st, fac_i, fac_f, prm64, prm32, b, k, prev, _I(MB), _I(HAS_B))
    update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, v)
    while st[b, NVAR] > prm64[P_WINDOW]:
        _prune_oldest(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, b)
    return v


@kernel
def add_observation(var_ts, var_bel, st, fac_i, fac_f, prm64, prm32, b, peer, zx, zy):
    """Outward factor from the newest variable to the peer's variable of the same ts: its
    index, or -1 when there is no variable or the factor exists already."""
    v = newest(var_ts, st, b)
    if v < 0:
        return -1
    ts = var_ts[b, v]
    if find_outward(st, fac_i, b, peer, ts) >= 0:
        return -1
    k = _append_factor(st, fac_i, fac_f, b, _I(OBSERVATION), v, _I(-1), peer, ts)
    _set_between(fac_f, b, k, zx, zy, prm32[P32_SIGMA_POSITION])
    if prm64[P_FIRST_AT_CREATION]:
        _first_message_to_b(var_bel, st, fac_i, fac_f, prm64, prm32, b, k, v, _I(RCOMP), _I(HAS_RCOMP))
    return k


@kernel
def add_variable_each(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, rows, ts, ox, oy, sigma):
    """`add_variable` of timestep ts for robot rows[j] with odometry (ox[j], oy[j]) and sigma[j]
    (float64, the values the firmware passes), for every j: a timestep boundary in one call."""
    for j in range(len(rows)):
        add_variable(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, rows[j], ts, ox[j], oy[j],
                     sigma[j])


@kernel
def add_observation_each(var_ts, var_bel, st, fac_i, fac_f, prm64, prm32, rows, peers, zx, zy):
    """`add_observation` of peers[j] at (zx[j], zy[j]) for robot rows[j], for every j in order."""
    for j in range(len(rows)):
        add_observation(var_ts, var_bel, st, fac_i, fac_f, prm64, prm32, rows[j], peers[j], zx[j], zy[j])
