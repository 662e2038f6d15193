"""The GBP exchange over arrays: answer a peer's request, take in its response.

The arithmetic of agent/exchange.py's two halves for robot b of a GraphBatch, on the arrays
agent/graph_kernels.py lays out (its rules hold here: the reference's float32 operations in
its order, room made by agent/graph_arrays.py before a call, one robot per call).

Rule 1: a response's items are read and written where the wire has them: `words`, the bytes
after the header as little-endian u32 (protocol/wire.py: 16 bytes an item, u32 ts | flag then
three float32; item i at words[4 i:4 i + 4]), and `vals`, the caller's float32 view of the
same memory, for the numbers; so an answer or an application is one kernel call, with no
Python number per item. The kernels make no view or reshape of their own: numba compiles
those with their error messages' string formatting (docs/decisions.md#d119). Both check the
items as the wire does (`_valid`) and say so: the caller raises the wire's error. Kernels
of that module are called through it (`GK.fire`), so the compiled forms call each other
(agent/jit.py rule 1); with the defence set, a remote message goes through agent/robust.py's
intake first (graph_kernels rule 6).
"""

from __future__ import annotations

import math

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
def answer(var_ts, var_bel, st, fac_i, fac_f, b, src, timesteps, words, vals):
    """The response to `src`'s request for `timesteps`, as the wire's items (rule 1: the ts
    words into `words`, the numbers into `vals`), with room for len(timesteps) + NFAC: its
    beliefs of those variables (ts | INVALID_FLAG where the variable is gone), then the
    messages of our outward factors to `src`, each marked as delivered. (The number of items
    written, whether the wire can carry them.)"""
    n = GK._I(0)  # not a bare 0 (agent/jit.py rule 7)
    for i in range(timesteps.shape[0]):
        ts = timesteps[i]
        v = GK.find_variable(var_ts, st, b, ts)
        if v >= 0 and var_bel[b, v, 2] > 0:
            words[4 * n] = ts
            for c in range(3):
                vals[4 * n + 1 + c] = var_bel[b, v, c]
        else:
            words[4 * n] = ts | INVALID_FLAG
            for c in range(3):
                vals[4 * n + 1 + c] = 0.0
        n += 1
    for k in range(st[b, NFAC]):
        if fac_i[b, k, KIND] == OBSERVATION and fac_i[b, k, PEER] == src and fac_i[b, k, HAS_RCOMP]:
            words[4 * n] = fac_i[b, k, TS]
            for c in range(3):
                vals[4 * n + 1 + c] = fac_f[b, k, RCOMP + c]
                fac_f[b, k, RDEL + c] = fac_f[b, k, RCOMP + c]
            fac_i[b, k, HAS_RDEL] = 1
            n += 1
    return n, _valid(words, vals, n)


@kernel
def _valid(words, vals, n):
    """Whether the first n items pass the wire's check (protocol/wire.py `_check_items`): a
    valid item has ts <= MAX_TIMESTEP, finite numbers and 0 < lam; an invalid one (the flag
    set) carries zeros."""
    for i in range(n):
        ex, ey, lam = vals[4 * i + 1], vals[4 * i + 2], vals[4 * i + 3]
        if words[4 * i] & INVALID_FLAG:
            if ex != 0.0 or ey != 0.0 or lam != 0.0:
                return False
        elif not (lam > 0.0 and math.isfinite(lam) and math.isfinite(ex) and math.isfinite(ey)):
            return False
    return True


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
    elif impossible and R.judge(sus_score, sus_tests, b, peer, GK._B(True), GK._B(True), judging, memory, min_tests, alarm):
        return False, m0, m1, m2
    return True, m0, m1, m2


@kernel
def apply(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_peer, rem_msg, prm64, prm32, sus_score, sus_tests, b, peer,
          n_beliefs, words, vals, eager, check):
    """Store the peer's beliefs for our outward factors, fold its messages into our beliefs
    (agent/exchange.apply_payload): the response's items as the wire has them (rule 1). With
    `check`, False and nothing changed when the wire would refuse them (without: numbers
    from a test or tool, hostile ones too, meet the graph's own guards)."""
    n_items = words.shape[0] // 4
    if check and not _valid(words, vals, n_items):
        return False
    for i in range(n_beliefs):
        tsf = np.int64(words[4 * i])
        k = GK.find_outward(st, fac_i, b, peer, tsf & ~INVALID_FLAG)
        if k < 0:
            continue
        if tsf & INVALID_FLAG:  # the peer's variable is gone: the factor goes too
            GK.remove_factor(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, b, k)
            continue
        GK._store(fac_i, fac_f, b, k, GK._I(RBEL), GK._I(HAS_RBEL), vals[4 * i + 1], vals[4 * i + 2],
                  vals[4 * i + 3])
        if eager:
            GK.fire(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, b, k)
    touched = np.empty(n_items - n_beliefs, np.int64)
    n_touched = 0
    for i in range(n_beliefs, n_items):
        tsf = np.int64(words[4 * i])
        valid = (tsf & INVALID_FLAG) == 0
        m0, m1, m2 = vals[4 * i + 1], vals[4 * i + 2], vals[4 * i + 3]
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
    return True


# intake's verdict on each packet
SLOW, APPLIED, ANSWERED = 0, 1, 2
_VERSION = 1  # protocol.wire.VERSION (a literal keeps kernels standalone, as INVALID_FLAG)
_GBP_REQUEST, _GBP_RESPONSE = 1, 2  # protocol.wire.MessageType


@kernel
def intake(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_peer, rem_msg, prm64, prm32, sus_score, sus_tests,
           rows, ids, at, src, dst, off, size, words, values, eager):
    """A tick's radio packets for many robots in one call (agent/radio_intake.py), as the
    radio's columns (protocol/packet_batch.py): packet k is for index at[k] of the batch (row
    rows[at[k]], robot ids[at[k]]), from src[k], its payload words[off[k] / 4:(off[k] +
    size[k]) / 4] (rule 1: u32 words, header included, and `values` their float32 view); an
    index's packets are consecutive, in arrival order.

    A GBP response that the wire and the firmware accept is applied (APPLIED); a GBP request
    they accept is answered (ANSWERED, header and items). Anything else (a payload that is not
    whole words or not for that robot, a knowledge message, any fault the robot's own intake
    would count, arrays without room) is SLOW, and so is every later packet of that robot:
    the caller gives them to the robot's `_receive` in order, which counts and grows as it
    always has. Nothing is changed for a SLOW packet before its verdict, so the robot's own
    intake sees its graph as it would have.

    Returns the answers as columns (index, from, to, byte offset, byte size) over the
    returned words, and the SLOW packets' numbers: one call a tick, with no array made per
    tick in Python (what made the batched step dear at small batches), and one kernel to
    compile."""
    n = at.shape[0]
    b_rows = np.empty(n, np.int64)
    me = np.empty(n, np.int64)
    begin = np.zeros(n, np.int64)
    end = np.zeros(n, np.int64)
    n_words = 0
    for k in range(n):
        i = at[k]
        b_rows[k] = rows[i]
        me[k] = ids[i]
        if (off[k] | size[k]) & 3 == 0 and dst[k] == me[k] and size[k] > 0:
            begin[k] = off[k] >> 2
            end[k] = (off[k] + size[k]) >> 2
        n_words += end[k] - begin[k] + 4 * st[b_rows[k], NFAC] + 3  # room for every answer
    out_words = np.empty(n_words, np.uint32)
    out_start = np.empty(n + 1, np.int64)
    status = np.empty(n, np.int64)
    o = 0
    slow_row = -1
    robust = prm64[P_ROBUST] != 0.0
    for k in range(n):
        out_start[k] = o
        status[k] = SLOW
        b = b_rows[k]
        if b == slow_row:
            continue
        a, e = begin[k], end[k]
        if e - a >= 3:
            w0, w1, w2 = np.int64(words[a]), np.int64(words[a + 1]), np.int64(words[a + 2])
            kind, version, s = w0 & 0xFF, (w0 >> 8) & 0xFF, w0 >> 16
            d, na, nb, seq = w1 & 0xFFFF, w1 >> 16, w2 & 0xFFFF, w2 >> 16
            if version == _VERSION and d == me[k] and s == src[k]:
                if kind == _GBP_RESPONSE and e - a == 3 + 4 * (na + nb):
                    most = 0  # the row's fullest variable's remote messages (no np.max to compile)
                    for v in range(rem_n.shape[1]):
                        most = max(most, rem_n[b, v])
                    room = most + nb <= rem_peer.shape[2] and (not robust or R.slot(sus_tests, b, s)[0] >= 0)
                    if room and apply(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_peer, rem_msg, prm64, prm32,
                                      sus_score, sus_tests, b, s, na, words[a + 3:e], values[a + 3:e], eager,
                                      np.bool_(True)):
                        status[k] = APPLIED
                elif kind == _GBP_REQUEST and nb == 0 and e - a == 3 + na:
                    n_max = na + st[b, NFAC]
                    if o + 3 + 4 * n_max <= out_words.shape[0]:
                        asked = np.empty(na, np.int64)
                        for i in range(na):
                            asked[i] = words[a + 3 + i]
                        item_words, item_vals = np.empty(4 * n_max, np.uint32), np.empty(4 * n_max, np.float32)
                        m, valid = answer(var_ts, var_bel, st, fac_i, fac_f, b, s, asked, item_words, item_vals)
                        if valid:  # else the robot's own answer raises the wire's error (marking again is idempotent)
                            out_words[o] = _GBP_RESPONSE | (_VERSION << 8) | (me[k] << 16)
                            out_words[o + 1] = s | (na << 16)
                            out_words[o + 2] = (m - na) | (seq << 16)
                            for i in range(m):  # the items' words, their numbers' bits
                                out_words[o + 3 + 4 * i] = item_words[4 * i]
                                for c in range(1, 4):
                                    out_words[o + 3 + 4 * i + c] = np.float32(item_vals[4 * i + c]).view(np.uint32)
                            o += 3 + 4 * m
                            status[k] = ANSWERED
        if status[k] == SLOW:
            slow_row = b
    out_start[n] = o
    n_ans = n_slow = 0
    for k in range(n):
        if status[k] == ANSWERED:
            n_ans += 1
        elif status[k] == SLOW:
            n_slow += 1
    a_at, a_src, a_dst = np.empty(n_ans, np.int64), np.empty(n_ans, np.int64), np.empty(n_ans, np.int64)
    a_off, a_size = np.empty(n_ans, np.int64), np.empty(n_ans, np.int64)
    slow = np.empty(n_slow, np.int64)
    j = q = 0
    for k in range(n):
        if status[k] == ANSWERED:
            a_at[j], a_src[j], a_dst[j] = at[k], me[k], src[k]
            a_off[j], a_size[j] = out_start[k] << 2, (out_start[k + 1] - out_start[k]) << 2  # bytes
            j += 1
        elif status[k] == SLOW:
            slow[q] = k
            q += 1
    return a_at, a_src, a_dst, a_off, a_size, out_words[:out_start[n]], slow


_MAX_TIMESTEP = INVALID_FLAG - 1  # protocol.wire.MAX_TIMESTEP
_MAX_COUNT = 0xFFFF  # protocol.wire.MAX_COUNT


@kernel
def requests(st, fac_i, rows, src, dst, seq, max_id):
    """Many robots' GBP requests in one call: request k, robot row rows[k]'s from src[k] to
    dst[k] with sequence number seq[k], as the wire's u32 words: the header, then the
    timesteps of the row's outward factors that point at dst[k], ascending (agent/exchange.py
    make_request, encoded as protocol/wire.py does). Returns the words, each request's byte
    offset and size in them, and whether every id (0..max_id), timestep and count fits the
    wire (if not, the caller lets the wire raise its error)."""
    m = rows.shape[0]
    n_words = 0
    fits = True
    for k in range(m):
        n_words += 3 + st[rows[k], NFAC]
        if src[k] < 0 or dst[k] < 0 or src[k] > max_id or dst[k] > max_id:
            fits = False
    out_words = np.empty(n_words, np.uint32)
    off = np.empty(m, np.int64)
    size = np.empty(m, np.int64)
    o = 0
    for k in range(m):
        ts = outward_timesteps(st, fac_i, rows[k], dst[k])
        n = ts.shape[0]
        if n > _MAX_COUNT:
            fits = False
        out_words[o] = _GBP_REQUEST | (_VERSION << 8) | (src[k] << 16)
        out_words[o + 1] = dst[k] | (n << 16)
        out_words[o + 2] = seq[k] << 16
        for i in range(n):
            if ts[i] < 0 or ts[i] > _MAX_TIMESTEP:
                fits = False
            out_words[o + 3 + i] = ts[i]
        off[k] = o << 2
        size[k] = (3 + n) << 2
        o += 3 + n
    return out_words[:o], off, size, fits
