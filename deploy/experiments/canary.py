"""The canary: a few very short runs whose outputs, byte for byte, are what the sweep cache keys on.

Why: the cache (deploy/experiments/sweep.py) must serve a run only to code that would compute
the same result. Hashing the source text does that, but it also throws the whole cache away
for a comment or a refactor that moves no bit. The canary keys on what the code *does*
instead: it runs the firmware and the world through every result-deciding path, briefly, and
hashes everything those runs put out. Code that gives the same canary bytes gives the same
digest; a change that moves a single bit of a canary run gives another.

Rules:
1. RUNS are short deterministic in-process runs modelled on tools/same_results.py's nine
   scenarios (that tool is the exhaustive check; this is its few-seconds sample): the paper's
   convergence, eager exchange, comms dwell with belief re-anchoring, push collisions at a
   slow t_message, the other options the archived sweeps use (stand-in, post-step velocity,
   fired first message, the authors' physics, reflection), shape formation with a short
   interval, logistics with DSA-KE and moving carriers and with DSA-RW, a lossy, bursty,
   delayed, reordering, duplicating, budgeted radio with one robot of each adversary kind and
   the robust defence and a metric plugin, and two swarms above world/neighbours.DENSE_MAX
   robots (the spatial-index path). Together they cost about 2 s of CPU (with the imports,
   2.5 s). They run as `dsa sim` does (deploy/runners/inprocess.py), not through
   sweep.run_one: the sweep's own logic is CACHE_VERSION's (and this module imports nothing
   of the sweep's, which imports it).
2. What is hashed per run: its name and settings; its summary (RunResult.summary(), the
   --json object) without the wall-clock keys (WALL_CLOCK) and the provenance keys
   (deploy/config.PROVENANCE_KEYS: they describe a run, they do not decide it); every column
   of its time series and per-robot rows (World.timeseries(), World.robot_rows(): name,
   dtype, the raw bytes); every robot's final factor graph as `dsa sim --export-graph` writes
   it (Firmware.export_graph()); and every robot's t_met_half. Then the built-in plugins'
   kinds and names (protocol/plugins.py), without dsa-swarm's version or the entry points'
   paths: their code is what the canary runs, and a version bump or a move to another module
   alone moves no result. A third-party plugin is not run by the canary and not part of its
   digest, so installing one changes no key: a spec that names one keys on its distribution
   and version (sweep.spec_plugins).
3. Deterministic: no clock, no thread (the step watch is off), nothing hashed that depends on
   the working directory, the process or PYTHONHASHSEED. The digest is computed once per
   process (functools.cache); a sweep computes it in its parent, before any worker starts.
4. What it cannot see: a change that moves results only outside its coverage (a robot count,
   a duration, an option or a plugin's branch none of RUNS reaches, e.g. something that
   happens only after minutes of simulated time), and a change of the sweep's own logic
   (sweep.run_one's early stop and subsampling). For those, bump sweep.CACHE_VERSION, or the
   behaviour's entry of sweep.BEHAVIOUR_REVISIONS, by hand; and `python tools/same_results.py`
   remains the check that a change meant to move nothing moves nothing.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from typing import Any

from dsa.world.neighbours import DENSE_MAX

WALL_CLOCK = ("wall_s", "rtf", "cpu_s", "rtf_cpu")
"""Summary keys that measure the machine, not the run."""

DENSITY = 0.4
"""Robots per m^2 of the large runs (the paper's: 10 robots in 25 m^2)."""
LARGE = DENSE_MAX + 8
"""Robots of the large runs: above DENSE_MAX, so sensing and the radio's gate take the
KD-tree path of world/neighbours.py (rule 1), whatever DENSE_MAX becomes."""
LARGE_ARENA = round(math.sqrt(LARGE / DENSITY), 2)

RUNS: dict[str, dict[str, Any]] = {
    "convergence": {"robots": 8, "arena": 3.0, "duration": 20.0, "seed": 1},
    "convergence-eager": {"robots": 8, "arena": 3.0, "duration": 15.0, "eager": True, "seed": 2},
    "convergence-dwell-belief": {"robots": 8, "arena": 3.0, "duration": 15.0, "comms_dwell": 1.0,
                                 "reanchor": "belief", "seed": 3},
    "convergence-push-slow": {"robots": 8, "arena": 3.0, "duration": 15.0, "rw_collision": "push",
                              "t_message": 0.5, "seed": 4},
    "convergence-options": {"robots": 8, "arena": 3.0, "duration": 15.0, "standin": 0.3,
                            "velocity_sensor": "post_step", "first_message": "fired", "physics": "authors",
                            "rw_collision": "reflect", "seed": 10},
    "shapes": {"scenario": "shapes", "robots": 10, "arena": 2.0, "duration": 20.0, "shape_interval": 2.0,
               "seed": 5},
    "logistics-ke": {"scenario": "logistics", "robots": 8, "arena": 2.5, "carriers": 3, "v_agg": 0.05,
                     "duration": 25.0, "seed": 6},
    "logistics-rw": {"scenario": "logistics", "behaviour": "rw", "robots": 8, "arena": 3.0, "carriers": 2,
                     "duration": 15.0, "seed": 7},
    "radio-adversaries": {"robots": 10, "arena": 3.0, "duration": 15.0, "seed": 8,
                          "radio_loss": 0.1, "radio_burst_fraction": 0.2, "radio_burst_s": 0.5,
                          "radio_edge_loss": 0.3, "radio_latency": 0.1, "radio_jitter": 0.05,
                          "radio_reorder": 0.1, "radio_duplicate": 0.05, "radio_budget": 400.0,
                          "adversary": ["0:spoof", "1:replay:0.5", "2:silent", "3:noisy"], "defence": "robust",
                          "metric": ["nearest_neighbour"]},
    "swarm-large": {"robots": LARGE, "arena": LARGE_ARENA, "duration": 2.0, "seed": 9},
    "logistics-large": {"scenario": "logistics", "robots": LARGE, "arena": LARGE_ARENA, "carriers": 4,
                        "v_agg": 0.05, "duration": 2.0, "seed": 11},
}
"""Name -> make_settings keywords (rule 1). Changing one changes the digest, and so every key."""

@functools.cache
def canary_digest() -> str:
    """The canary's digest (rules 2, 3): 16 hex digits of a SHA-256, computed once per process."""
    h = hashlib.sha256(b"dsa canary 1\0")
    for name, kw in RUNS.items():
        _update(h, f"run {name}", kw)
        for part, data in _outputs(name, functools.partial(run_outputs, kw)):
            _update(h, part, data)
    _update(h, "plugins", plugin_identity())
    return h.hexdigest()[:16]


def _outputs(name: str, run: Callable[[], Any]) -> Any:
    """A canary run's outputs; its failure names it (no sweep can be keyed, so none starts)."""
    try:
        return run()
    except Exception as exc:
        raise RuntimeError(f"the cache key's canary run '{name}' failed (deploy/experiments/canary.py): "
                           f"{type(exc).__name__}: {exc}") from exc


def run_outputs(kw: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """(part, data) of one canary run, in a fixed order (rule 2): what the digest hashes of it."""
    from dsa.report import jsonable
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    result = run_inprocess(make_settings(**kw), plugin_timeout=None)  # no watch thread (rule 3)
    assert result.firmware is not None  # an in-process run keeps its firmware
    fws = [result.firmware[i] for i in sorted(result.firmware)]
    return [("summary", _drop(jsonable(result.summary()))),
            ("timeseries", result.world.timeseries()),
            ("robots", result.world.robot_rows()),
            ("graphs", jsonable({"robots": [fw.export_graph() for fw in fws]})),
            ("t_met_half", [fw.t_met_half for fw in fws])]


def plugin_identity() -> list[list[str]]:
    """Every built-in plugin as [kind, name, distribution] (rule 2): what the canary can run.
    Third-party plugins are not part of the digest (installing one moves no built-in result);
    a spec that names one keys on its distribution and version (sweep.spec_plugins)."""
    from dsa.config import DISTRIBUTION
    from dsa.protocol import plugins

    return sorted([p.kind, p.name, p.distribution] for p in plugins.all_plugins() if p.distribution == DISTRIBUTION)


def _drop(summary: Mapping[str, Any]) -> dict[str, Any]:
    """A result object without what describes the run rather than decides it (rule 2)."""
    from dsa.config import PROVENANCE_KEYS

    return {k: v for k, v in summary.items() if k not in WALL_CLOCK and k not in PROVENANCE_KEYS}


def _update(h: Any, part: str, data: Any) -> None:
    """Feed one named part: arrays by name, dtype, shape and raw bytes; the rest as canonical JSON."""
    import numpy as np

    h.update(f"\0{part}\0".encode())
    if isinstance(data, Mapping) and data and all(isinstance(v, np.ndarray) for v in data.values()):
        for col, a in data.items():  # the world's column order is part of its output
            a = np.ascontiguousarray(a)
            h.update(f"{col}\0{a.dtype.str}\0{a.shape}\0".encode())
            h.update(a.tobytes())
        return
    h.update(json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True).encode())
