"""The GBP exchange over arrays: answer a peer's request, take in its response.

The arithmetic of agent/exchange.py's two halves for robot b of a GraphBatch, on the arrays
agent/graph_kernels.py lays out (its rules hold here: the reference's float32 operations in
its order, room made by agent/graph_arrays.py before a call, one robot per call). Kernels
of that module are called through it (`GK.fire`), so the compiled forms call each other
(agent/jit.py rule 1); with the defence set, a remote message goes through agent/robust.py's
intake first (graph_kernels rule 6).
"""

from __future__ import annotations

import numpy as np

from . import graph_kernels as GK
from . import robust as R
from .graph_kernels import (
    FLOPS,
    HAS_RBEL,
    HAS_RCOMP,
    HAS_RDEL,
    INVALID_FLAG,
    JUDGE,
    KIND,
    NFAC,
    OBSERVATION,
    P32_K,
    P32_LAM_OBS,
    P_ALARM,
    P_EPS,
    P_GATE,
    P_IMPOSSIBLE,
    P_K2,
    P_MEMORY,
    P_MIN_TESTS,
    P_REL,
    P_ROBUST,
    PEER,
    RBEL,
    RCOMP,
    RDEL,
    TS,
)
from .jit import kernel


@kernel
def outward_timesteps(st, fac_i, b, peer):
    """The timesteps of the outward factors that point at `peer`, ascending."""
    n = 0
    for k in range(st[b, NFAC]):
        if fac_i[b, k, KIND] == OBSERVATION and fac_i[b, k, PEER] == peer:
            n += 1
    out = np.empty(n, np.int64)
    n = 0
    for k in range(st[b, NFAC]):
        if fac_i[b, k, KIND] == OBSERVATION and fac_i[b, k, PEER] == peer:
            j = n  # insertion sort: a handful of timesteps, and no sort routine to compile
            ts = fac_i[b, k, TS]
            while j > 0 and out[j - 1] > ts:
                out[j] = out[j - 1]
                j -= 1
            out[j] = ts
            n += 1
    return out


@kernel
def answer(var_ts, var_bel, st, fac_i, fac_f, b, src, timesteps, out_ts, out_val):
    """The response to `src`'s request for `timesteps` into out_ts/out_val (room for
    len(timesteps) + NFAC items): its beliefs of those variables (ts | INVALID_FLAG where the
    variable is gone), then the messages of our outward factors to `src`, each marked as
    delivered. The number of items written."""
    n = 0
    for i in range(timesteps.shape[0]):
        ts = timesteps[i]
        v = GK.find_variable(var_ts, st, b, ts)
        if v >= 0 and var_bel[b, v, 2] > 0:
            out_ts[n] = ts
            out_val[n, 0] = var_bel[b, v, 0]
            out_val[n, 1] = var_bel[b, v, 1]
            out_val[n, 2] = var_bel[b, v, 2]
        else:
            out_ts[n] = ts | INVALID_FLAG
            for c in range(3):
                out_val[n, c] = 0.0
        n += 1
    for k in range(st[b, NFAC]):
        if fac_i[b, k, KIND] == OBSERVATION and fac_i[b, k, PEER] == src and fac_i[b, k, HAS_RCOMP]:
            out_ts[n] = fac_i[b, k, TS]
            for c in range(3):
                out_val[n, c] = fac_f[b, k, RCOMP + c]
                fac_f[b, k, RDEL + c] = fac_f[b, k, RCOMP + c]
            fac_i[b, k, HAS_RDEL] = 1
            n += 1
    return n


@kernel
def _set_remote(var_ts, st, rem_n, rem_peer, rem_msg, prm64, b, ts, peer, valid, m0, m1, m2):
    """Store (or, not valid, drop) peer's message into our variable of ts: its slot, or -1
    when nothing changed (the reference: tests/reference/factor_graph.py)."""
    v = GK.find_variable(var_ts, st, b, ts)
    if v < 0:
        return -1
    n = rem_n[b, v]
    at = -1
    for r in range(n):
        if rem_peer[b, v, r] == peer:
            at = r
            break
    if not valid:
        if at < 0:
            return -1
        for r in range(at, n - 1):  # a dict's pop: the later entries keep their order
            rem_peer[b, v, r] = rem_peer[b, v, r + 1]
            for c in range(3):
                rem_msg[b, v, r, c] = rem_msg[b, v, r + 1, c]
        rem_n[b, v] = n - 1
        return v
    if not GK._usable(m0, m1, m2, prm64[P_EPS], 0.0):
        return -1
    if at < 0:  # a new key goes last; an existing one keeps its place
        at = n
        rem_peer[b, v, at] = peer
        rem_n[b, v] = n + 1
    rem_msg[b, v, at, 0] = m0
    rem_msg[b, v, at, 1] = m1
    rem_msg[b, v, at, 2] = m2
    return v


@kernel
def _robust_message(var_ts, var_bel, st, rem_n, rem_peer, rem_msg, prm64, prm32, sus_score, sus_tests, b, ts,
                    peer, m0, m1, m2):
    """The defence's intake of peer's message for our variable of ts (rule 6): (keep, the
    message capped and weighted)."""
    v = GK.find_variable(var_ts, st, b, ts)
    if v < 0:
        return True, m0, m1, m2  # no such variable: nothing is stored, nothing tested
    impossible = not float(m2) <= prm64[P_IMPOSSIBLE]
    m0, m1, m2 = R.cap(m0, m1, m2, prm32[P32_LAM_OBS])
    c0, c1, c2 = var_bel[b, v, 0], var_bel[b, v, 1], var_bel[b, v, 2]
    ref = float(c2)
    for r in range(rem_n[b, v]):
        if rem_peer[b, v, r] == peer:  # the cavity: our belief without the peer's last message
            c0, c1, c2 = c0 - rem_msg[b, v, r, 0], c1 - rem_msg[b, v, r, 1], c2 - rem_msg[b, v, r, 2]
            break
    memory, min_tests, alarm = int(prm64[P_MEMORY]), int(prm64[P_MIN_TESTS]), prm64[P_ALARM]
    judging = st[b, JUDGE] != 0
    if GK._usable(m0, m1, m2, prm64[P_EPS], 0.0) and GK._usable(c0, c1, c2, prm64[P_EPS], prm64[P_REL] * ref):
        d2 = R.message_d2(m0, m1, m2, c0, c1, c2)
        st[b, FLOPS] += R.OPS_ROBUST_MESSAGE
        if R.judge(sus_score, sus_tests, b, peer, impossible or not d2 <= prm64[P_GATE], impossible, judging,
                   memory, min_tests, alarm):
            return False, m0, m1, m2
        weighted, w = R.huber(d2, prm64[P_K2], prm32[P32_K])
        if weighted:
            m0, m1, m2 = m0 * w, m1 * w, m2 * w
    elif impossible and R.judge(sus_score, sus_tests, b, peer, True, True, judging, memory, min_tests, alarm):
        return False, m0, m1, m2
    return True, m0, m1, m2


@kernel
def apply(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_peer, rem_msg, prm64, prm32, sus_score, sus_tests, b, peer,
          n_beliefs, in_ts, in_val, eager):
    """Store the peer's beliefs for our outward factors, fold its messages into our beliefs
    (agent/exchange.apply_flat): in_ts[i] is ts | flag, in_val[i] the item's three floats."""
    for i in range(n_beliefs):
        tsf = in_ts[i]
        k = GK.find_outward(st, fac_i, b, peer, tsf & ~INVALID_FLAG)
        if k < 0:
            continue
        if tsf & INVALID_FLAG:  # the peer's variable is gone: the factor goes too
            GK.remove_factor(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, k)
            continue
        GK._store(fac_i, fac_f, b, k, RBEL, HAS_RBEL, np.float32(in_val[i, 0]), np.float32(in_val[i, 1]),
               np.float32(in_val[i, 2]))
        if eager:
            GK.fire(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, b, k)
    n_items = in_ts.shape[0]
    touched = np.empty(n_items - n_beliefs, np.int64)
    n_touched = 0
    for i in range(n_beliefs, n_items):
        tsf = in_ts[i]
        valid = (tsf & INVALID_FLAG) == 0
        m0, m1, m2 = np.float32(in_val[i, 0]), np.float32(in_val[i, 1]), np.float32(in_val[i, 2])
        if valid and prm64[P_ROBUST] != 0.0:
            valid, m0, m1, m2 = _robust_message(var_ts, var_bel, st, rem_n, rem_peer, rem_msg, prm64, prm32,
                                                sus_score, sus_tests, b, tsf & ~INVALID_FLAG, peer, m0, m1, m2)
        v = _set_remote(var_ts, st, rem_n, rem_peer, rem_msg, prm64, b, tsf & ~INVALID_FLAG, peer, valid,
                        m0, m1, m2)
        if v >= 0:
            seen = False
            for j in range(n_touched):
                if touched[j] == v:
                    seen = True
            if not seen:
                touched[n_touched] = v
                n_touched += 1
    for j in range(n_touched):
        GK.update_belief(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, touched[j])
