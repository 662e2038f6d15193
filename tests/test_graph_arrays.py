"""The array graph (agent/graph_arrays.py) against the reference LocalGraph, bit for bit.

Random sequences of every operation the firmware makes (new variables, observations, random
firings, answers to requests, responses with invalid flags and hostile numbers) are applied to
both (with the defence: the reference RobustGraph, the detector judging or not, and messages
of impossible precision); after each one the exported graphs, as JSON (which keeps -0.0 and NaN apart), and the
operation counts must be equal. test_python_form_matches replays in a child process with
NUMBA_DISABLE_JIT=1: the kernels as Python must give the same bits as compiled.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.agent import exchange
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.graph_arrays import GraphBatch, RowGraph
from dsa.protocol.wire import INVALID_FLAG
from tests.reference.factor_graph import LocalGraph
from tests.reference.robust_graph import RobustGraph

VARIANTS = {
    "paper": {},
    "belief-reanchor": {"reanchor": "belief"},
    "fired-first": {"first_message": "fired"},
    "standin": {"sigma_standin": 0.5},
    "eager": {"eager": True},
    "small-window": {"n_window": 2},
    "robust": {"defence": "robust"},
    "robust-eager": {"defence": "robust", "eager": True},
    "robust-standin": {"defence": "robust", "sigma_standin": 0.5, "suspicion_min_tests": 2},
}


def _same(ref: LocalGraph, arr: RowGraph) -> None:
    assert json.dumps(ref.export(), sort_keys=True) == json.dumps(arr.export(), sort_keys=True)
    assert (ref.ops.flops, ref.ops.damping_ops) == (arr.flops, arr.damping_ops)
    assert len(ref.factors) == arr.n_factors and len(ref.variables) == arr.n_variables
    assert tuple(ref.newest.belief) == tuple(arr.newest_belief)
    assert ref.newest.ts == arr.newest_ts
    if isinstance(ref, RobustGraph):
        assert ref.suspicion_report() == arr.suspicion_report()
        assert {p: (float(sc), n) for p, (sc, n) in ref.suspects.items()} == arr.suspects
        assert all(ref.named(p) == arr.named(p) for p in range(60))


def _number(rng: np.random.Generator) -> float:
    """Mostly plausible float32 values, sometimes hostile ones."""
    u = rng.random()
    if u < 0.03:
        return float(rng.choice([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-30, 3e38]))
    if u < 0.06:
        return float(np.float32(rng.normal(0.0, 1e4)))  # beyond the defence's bounds on precision
    return float(np.float32(rng.normal(0.0, 30.0)))


def replay(seed: int, params: FirmwareParams, steps: int = 250) -> None:
    rng = np.random.default_rng(seed)
    ref = RobustGraph(params) if params.defence == "robust" else LocalGraph(params)
    arr = RowGraph.alone(params)
    ts = int(rng.integers(0, 5))
    ref.add_first_variable(ts)
    arr.add_first_variable(ts)
    _same(ref, arr)
    peers = [1, 2, 3, 4, 5, 5, 40]
    if isinstance(ref, RobustGraph):  # more peers than the detector's first 16 slots, and large ids
        peers += list(range(6, 26)) + [300, 65535]
    for _ in range(steps):
        if isinstance(ref, RobustGraph) and rng.random() < 0.1:
            ref.judging = arr.judging = bool(rng.random() < 0.7)
        op = rng.random()
        if op < 0.15:
            ts += int(rng.choice([1, 1, 1, 2]))
            odom = (float(rng.normal(0, 0.3)), float(rng.normal(0, 0.3)))
            sigma = float(np.float32(max(0.005, abs(rng.normal(0, 0.05)))))
            ref.add_variable(ts, odom, sigma)
            arr.add_variable(ts, odom, sigma)
        elif op < 0.35:
            peer = int(rng.choice(peers))
            z = (float(rng.normal(0, 0.3)), float(rng.normal(0, 0.3)))
            f = ref.add_observation(peer, z)
            k = arr.add_observation(peer, z)
            assert (f is None) == (k < 0)
        elif op < 0.65:
            k = int(rng.integers(len(ref.factors)))
            ref.fire(ref.factors[k])
            arr.fire_at(k)
        elif op < 0.8:
            peer = int(rng.choice(peers))
            assert ref.outward_timesteps(peer) == arr.outward_timesteps(peer)
            # the timesteps a request can carry (the wire's u32, below the invalid flag)
            asked = tuple(sorted({max(0, ts - int(d)) for d in rng.integers(0, 14, size=int(rng.integers(0, 5)))}))
            want = ref.answer_flat(peer, asked)
            assert arr.answer_flat(peer, asked) == want
        else:
            peer = int(rng.choice(peers))
            flat: list = []
            mine = list(ref.outward_timesteps(peer)) or [ts]
            n_beliefs = int(rng.integers(0, 4))
            for _ in range(n_beliefs):
                t = int(rng.choice(mine)) if rng.random() < 0.8 else ts - int(rng.integers(0, 12))
                flag = INVALID_FLAG if rng.random() < 0.15 else 0
                flat += (t | flag, _number(rng), _number(rng), abs(_number(rng)))
            for _ in range(int(rng.integers(0, 4))):
                t = ts - int(rng.integers(0, 12))
                flag = INVALID_FLAG if rng.random() < 0.2 else 0
                lam = abs(_number(rng)) if rng.random() < 0.9 else -abs(_number(rng))
                flat += (t | flag, _number(rng), _number(rng), lam)
            exchange.apply_flat(ref, peer, n_beliefs, tuple(flat), params.eager)
            arr.apply_flat(peer, n_beliefs, tuple(flat), params.eager)
        _same(ref, arr)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # the reference's float32 scalars warn on 3e38
@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # and on inf * 0 (the cap of an inf)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_array_graph_matches_reference(variant: str, seed: int) -> None:
    replay(seed, FirmwareParams(**VARIANTS[variant]))


def test_batch_rows_are_independent() -> None:
    """Two robots in one batch: each row is what it would be alone (batch size changes nothing)."""
    p = FirmwareParams()
    batch = GraphBatch(p, 3)
    rows = [batch.row(b) for b in range(3)]
    alone = [RowGraph.alone(p) for _ in range(3)]
    rng = np.random.default_rng(7)
    for b in range(3):
        rows[b].add_first_variable(b)
        alone[b].add_first_variable(b)
    for step in range(300):
        b = int(rng.integers(3))
        peer = int(rng.integers(5, 40))
        for g in (rows[b], alone[b]):
            if step % 7 == 0:
                g.add_variable(g.newest_ts + 1, (0.1, -0.2), 0.02)
            elif step % 3 == 0:
                g.add_observation(peer, (0.3, 0.1))
            else:
                g.fire_at(step % g.n_factors)
        for r, a in zip(rows, alone):
            assert json.dumps(r.export()) == json.dumps(a.export())


_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from dsa.agent import graph_arrays
assert not graph_arrays.warm(), "NUMBA_DISABLE_JIT=1 should keep the kernels Python"
from test_graph_arrays import VARIANTS, replay
from dsa.agent.firmware_params import FirmwareParams
for name, kw in sorted(VARIANTS.items()):
    for seed in range(3):
        replay(seed, FirmwareParams(**kw), steps=120)
print("same")
"""


def test_python_form_matches() -> None:
    """Without a compiler (numba absent, or NUMBA_DISABLE_JIT=1) the kernels run as Python and
    still match the reference bit for bit."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    code = _CHILD.format(tests=str(Path(__file__).parent))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("same")


def test_sim_same_without_compiler() -> None:
    """A whole run (10 robots, 30 s, exchanges, windows pruned) gives the same result JSON with
    the kernels compiled and as Python."""
    import os
    import subprocess
    import sys

    def run(disable: str) -> dict:
        env = {**os.environ, "NUMBA_DISABLE_JIT": disable}
        out = subprocess.run([sys.executable, "-m", "dsa", "sim", "--robots", "10", "--duration", "30",
                              "--seed", "4", "--json"], env=env, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]
        res = json.loads(out.stdout)
        for k in ("wall_s", "rtf", "cpu_s", "rtf_cpu"):
            res.pop(k, None)
        return res

    compiled, python = run("0"), run("1")
    assert compiled["flops_per_s_per_robot"] > 0 and compiled["r_error_m"] < 1.0
    assert compiled == python


_HOSTILE = [0.0, -0.0, 1.0, -2.5, 1e-30, 3e38, math.inf, -math.inf, math.nan]


@settings(max_examples=200, deadline=None)
@given(items=st.lists(st.tuples(st.sampled_from([0, 1, 2, 3, INVALID_FLAG, INVALID_FLAG | 2, 0x7FFF_FFFF]),
                                st.sampled_from(_HOSTILE), st.sampled_from(_HOSTILE), st.sampled_from(_HOSTILE)),
                      max_size=5),
       n_beliefs=st.integers(0, 5))
def test_a_payload_is_refused_exactly_when_the_wire_refuses_it(items, n_beliefs) -> None:
    """The array graph reads a response's items in place (agent/exchange_kernels.py rule 1):
    its check of them must refuse what protocol/wire.py refuses, with the wire's own error,
    and change nothing then; what passes must have the effect of the decoded numbers."""
    import struct

    from dsa.protocol import wire

    n_beliefs = min(n_beliefs, len(items))
    body = b"".join(struct.pack("<Ifff", *it) for it in items)
    payload = wire.HEADER.pack(wire.MessageType.GBP_RESPONSE, wire.VERSION, 1, 0, n_beliefs,
                               len(items) - n_beliefs, 9) + body
    p = FirmwareParams()
    g, twin = RowGraph.alone(p), RowGraph.alone(p)
    for x in (g, twin):
        x.add_first_variable(0)
        x.add_observation(1, (0.2, 0.1))
        x.add_variable(1, (0.1, 0.0), 0.05)
    before = json.dumps(g.export())
    try:
        _, _, _, _, flat = wire.decode_response_flat(payload)
    except wire.ProtocolError as want:
        with pytest.raises(wire.ProtocolError) as got:
            g.apply_payload(1, n_beliefs, payload, False)
        assert str(got.value) == str(want)
        assert json.dumps(g.export()) == before
        return
    g.apply_payload(1, n_beliefs, payload, False)
    twin.apply_flat(1, n_beliefs, flat, False)
    assert json.dumps(g.export()) == json.dumps(twin.export())


def test_an_answer_is_the_wire_encoding_of_its_numbers() -> None:
    """answer_payload writes the items in place behind the header: the same bytes as encoding
    answer_flat's numbers, on twin graphs (the answer marks messages delivered)."""
    from dsa.protocol import wire

    rng = np.random.default_rng(5)
    p = FirmwareParams()
    g, twin = RowGraph.alone(p), RowGraph.alone(p)
    for x in (g, twin):
        x.add_first_variable(0)
    n_answers = 0
    for step in range(200):
        op, peer = rng.random(), int(rng.integers(1, 4))
        for x in (g, twin):
            if op < 0.2:
                x.add_variable(x.newest_ts + 1, (0.1, -0.1), 0.03)
            elif op < 0.5:
                x.add_observation(peer, (0.3, 0.2))
            elif op < 0.8:
                x.fire_at(step % x.n_factors)
        asked = tuple(sorted({max(0, g.newest_ts - int(d)) for d in rng.integers(0, 12, size=3)}))
        got = g.answer_payload(0, peer, step, asked)
        n_beliefs, flat = twin.answer_flat(peer, asked)
        assert got == wire.encode_response_flat(0, peer, step, n_beliefs, flat)
        assert json.dumps(g.export()) == json.dumps(twin.export())
        n_answers += len(flat) // 4 > n_beliefs  # the answer carried messages too
    assert n_answers > 20
