"""The sweep cache keys on what the code does (deploy/experiments/canary.py), not on its text.

The canary digest is the same in any process, working directory and hash seed; it changes when
a result-deciding number of the firmware or the world changes, and not for a comment; a sweep
computes it once, in its parent; tools/pack_cache.py --rekey renames an archive's runs to
today's keys, and the committed archive serves today's code."""

from __future__ import annotations

import importlib.util
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from dsa.experiments import canary, sweep
from dsa.experiments.canary import canary_digest
from dsa.experiments.sweep import CACHE_VERSION, key_of, load_cached, run_one, run_sweep, spec_key

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "docs" / "results" / f"runs-cache-v{CACHE_VERSION}.tar.xz"
WALL_CLOCK = ("wall_s", "rtf", "cpu_s", "rtf_cpu")
PRINT_DIGEST = ("from dsa.experiments.canary import canary_digest; import dsa.agent.firmware as f; "
                "print(canary_digest(), f.__file__)")


def _layout(tmp: Path) -> Path:
    """A copy of this tree laid out as the wheel installs it (deploy/ as dsa/, the cores inside),
    as tools/same_results.py lays out a namespaced revision; returns the PYTHONPATH entry."""
    ns = tmp / "ns"
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "ros2", "systemd")
    shutil.copytree(ROOT / "deploy", ns / "dsa", ignore=skip)
    for core in ("agent", "world", "protocol"):
        shutil.copytree(ROOT / core, ns / "dsa" / core, ignore=skip)
    return ns


@pytest.fixture(scope="module")
def digests(tmp_path_factory) -> dict[str, tuple[str, str]]:
    """name -> (digest, the firmware module it ran), each computed in its own process, all at once."""
    tmp = tmp_path_factory.mktemp("canary")
    commented = _layout(tmp)
    fw = commented / "dsa" / "agent" / "firmware.py"
    text = fw.read_text()
    assert "from __future__ import annotations\n" in text
    fw.write_text(text.replace("from __future__ import annotations\n",
                               "from __future__ import annotations\n\n# a comment moves no result\n", 1)
                  + "# and neither does this one\n")
    base = {k: v for k, v in os.environ.items() if k not in ("PYTHONHASHSEED", "PYTHONPATH")}
    runs = {
        "other hash seed, other directory": ({"PYTHONHASHSEED": "12345"}, PRINT_DIGEST),
        "comment in agent/firmware.py": ({"PYTHONPATH": str(commented), "PYTHONHASHSEED": "7"}, PRINT_DIGEST),
        "firmware damping 0.75": ({}, "import dsa.protocol.paper as p; p.R_DAMP = 0.75; " + PRINT_DIGEST),
        "world t_conv over 59 ticks": ({}, "import dsa.protocol.paper as p; p.CONV_TICKS = 59; " + PRINT_DIGEST),
    }
    procs = {name: subprocess.Popen([sys.executable, "-c", code], cwd=tmp, env={**base, **env}, text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for name, (env, code) in runs.items()}
    out: dict[str, tuple[str, str]] = {}
    for name, p in procs.items():
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, f"{name}: {stderr}"
        digest, module = stdout.split()
        out[name] = (digest, module)
    return out


def test_the_digest_is_the_same_in_any_process_directory_and_hash_seed(digests):
    assert canary_digest() == canary_digest()  # once per process
    assert canary_digest.cache_info().currsize == 1
    digest, module = digests["other hash seed, other directory"]
    assert digest == canary_digest()
    assert Path(module).resolve() == (ROOT / "agent" / "firmware.py").resolve()


def test_a_comment_does_not_change_the_digest(digests):
    digest, module = digests["comment in agent/firmware.py"]
    assert "/ns/dsa/agent/firmware.py" in module  # the commented copy ran, not this checkout
    assert digest == canary_digest()


@pytest.mark.parametrize("change", ["firmware damping 0.75", "world t_conv over 59 ticks"])
def test_a_result_deciding_change_changes_the_digest(digests, change):
    assert digests[change][0] != canary_digest()


def test_the_key_holds_the_digest_not_the_source_text():
    spec = {"scenario": "convergence", "robots": 4, "seed": 1}
    assert spec_key(spec) == spec_key(spec, digest=canary_digest()) == key_of(spec, canary_digest())
    assert spec_key(spec, digest="0" * 16) != spec_key(spec, digest="1" * 16)
    assert key_of(spec, None, 3) != spec_key(spec)  # CACHE_VERSION 3's keys (no canary) are not today's


def test_the_canary_covers_the_spatial_index_and_every_adversary_kind():
    from dsa.agent.adversaries import ADVERSARIES
    from dsa.world.neighbours import DENSE_MAX

    assert max(kw["robots"] for kw in canary.RUNS.values()) > DENSE_MAX
    used = {a.split(":")[1] for kw in canary.RUNS.values() for a in kw.get("adversary", ())}
    assert used == set(ADVERSARIES.names())
    assert {kw.get("scenario", "convergence") for kw in canary.RUNS.values()} == {"convergence", "shapes", "logistics"}


def _pid_digest() -> str:
    Path(os.environ["DSA_TEST_CANARY_CALLS"], f"{os.getpid()}").touch()
    return "c" * 16


def _where(spec: dict) -> dict:
    return {"pid": os.getpid(), "x": spec["x"]}


def test_a_sweep_computes_the_digest_in_its_parent_and_a_rerun_is_all_cache_hits(tmp_path, monkeypatch):
    calls = tmp_path / "calls"
    calls.mkdir()
    monkeypatch.setenv("DSA_TEST_CANARY_CALLS", str(calls))
    monkeypatch.setattr(sweep, "canary_digest", _pid_digest)
    specs = [{"x": i} for i in range(4)]
    recs = run_sweep(specs, tmp_path / "cache", workers=2, fn=_where, progress=False)
    assert {r["result"]["pid"] for r in recs} - {os.getpid()}  # the runs ran in workers...
    assert [p.name for p in calls.iterdir()] == [str(os.getpid())]  # ...the digest in the parent only
    assert sorted(p.stem for p in (tmp_path / "cache").glob("*.json")) == sorted(key_of(s, "c" * 16) for s in specs)


def test_a_real_sweep_rerun_is_all_cache_hits(tmp_path):
    specs = [{"scenario": "convergence", "robots": 3, "arena": 2.0, "duration": 2.0, "seed": s} for s in (1, 2)]
    first = run_sweep(specs, tmp_path / "cache", workers=1, progress=False)

    def never(spec):
        raise AssertionError(f"ran {spec}: it was cached")

    assert run_sweep(specs, tmp_path / "cache", workers=1, fn=never, progress=False) == first
    assert sorted(p.stem for p in (tmp_path / "cache").glob("*.json")) == sorted(spec_key(s) for s in specs)


def _pack_cache():
    spec = importlib.util.spec_from_file_location("pack_cache", ROOT / "tools" / "pack_cache.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _archive(path: Path, members: dict[str, dict], manifest: dict | None = None) -> None:
    with tarfile.open(path, "w:xz") as tar:
        for name, obj in [*members.items(), *([("cache-key.txt", manifest)] if manifest else [])]:
            data = json.dumps(obj).encode()
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def test_rekey_renames_an_archives_runs_to_todays_keys_and_leaves_stale_ones_out(tmp_path):
    pc = _pack_cache()
    good = {"scenario": "convergence", "robots": 4, "seed": 1, "duration": 3.0}
    ke = {"scenario": "logistics", "seed": 2}
    stale = {"scenario": "logistics", "seed": 3}
    rec = {k: {"spec": s, "result": {"t_conv_s": 1.0 + i}} for i, (k, s) in enumerate(
        [("good", good), ("ke", ke), ("stale", stale)])}
    v3 = tmp_path / "runs-cache-v3.tar.xz"  # CACHE_VERSION 3: no manifest, keyed without a canary
    _archive(v3, {f"{key_of(good, None, 3)}.json": rec["good"], f"{key_of(ke, None, 3)}.json": rec["ke"],
                  f"{key_of(stale, None, 3, {})}.json": rec["stale"]})  # named before KE's revision 2: stale
    out = tmp_path / "new.tar.xz"
    assert pc.main(["--rekey", str(v3), "--out", str(out), "--verify", "0"]) == 0
    cache = tmp_path / "cache"
    cache.mkdir()
    with tarfile.open(out) as tar:
        tar.extractall(cache, filter="data")
    assert load_cached(cache, good) == rec["good"] and load_cached(cache, ke) == rec["ke"]
    assert load_cached(cache, stale) is None and len(list(cache.glob("*.json"))) == 2
    m = json.loads((cache / "cache-key.txt").read_text())
    assert (m["cache_version"], m["canary"], m["runs"]) == (CACHE_VERSION, canary_digest(), 2)
    # an archive with a manifest is read with its own digest: re-keyed again (in place), the names stay
    with tarfile.open(out) as tar:
        names = sorted(n for n in tar.getnames() if n.endswith(".json"))
    assert pc.main(["--rekey", str(out), "--out", str(out), "--verify", "0"]) == 0
    with tarfile.open(out) as tar:
        assert sorted(n for n in tar.getnames() if n.endswith(".json")) == names
        history = json.loads(tar.extractfile("cache-key.txt").read())["rekeyed_from"]  # type: ignore[union-attr]
    assert [h["cache_version"] for h in history] == [3, CACHE_VERSION]
    again = tmp_path / "again.tar.xz"
    other = tmp_path / "other.tar.xz"  # made by code whose canary differs: its names are checked against that digest
    _archive(other, {f"{key_of(good, 'd' * 16)}.json": rec["good"], f"{spec_key(ke)}.json": rec["ke"]},
             {"cache_version": CACHE_VERSION, "canary": "d" * 16, "behaviour_revisions": dict(sweep.BEHAVIOUR_REVISIONS)})
    assert pc.main(["--rekey", str(other), "--out", str(again), "--verify", "0"]) == 0
    with tarfile.open(again) as tar:
        assert sorted(n for n in tar.getnames() if n.endswith(".json")) == [f"{spec_key(good)}.json"]


def test_the_committed_archive_serves_a_known_spec_with_todays_result():
    """A cheap spec of conv-vs-tmessage's full grid (4 robots, converged after 3 s): cached under
    today's key, and its result is what today's code computes."""
    spec = {"scenario": "convergence", "seed": 18, "duration": 600.0, "robots": 4, "arena": 3.1623,
            "t_message": 0.1, "stop": "conv"}
    with tarfile.open(ARCHIVE) as tar:
        manifest = json.loads(tar.extractfile("cache-key.txt").read())  # type: ignore[union-attr]
        if manifest["canary"] != canary_digest():
            pytest.skip(f"{ARCHIVE.name} was keyed by code whose canary ({manifest['canary']}) is not today's "
                        f"({canary_digest()}): re-key it (tools/pack_cache.py --rekey) if its results are today's")
        rec = json.loads(tar.extractfile(f"{spec_key(spec)}.json").read())  # type: ignore[union-attr]
    assert rec["spec"] == spec
    ours = run_one(spec)
    for k in WALL_CLOCK:
        ours.pop(k, None), rec["result"].pop(k, None)
    assert ours == rec["result"]


def test_rekey_verifies_the_archived_results_against_todays_code(tmp_path):
    pc = _pack_cache()
    spec = {"scenario": "convergence", "robots": 3, "arena": 2.0, "duration": 2.0, "seed": 4}
    result = run_one(spec)
    v3 = tmp_path / "runs-cache-v3.tar.xz"
    _archive(v3, {f"{key_of(spec, None, 3)}.json": {"spec": spec, "result": result}})
    assert pc.main(["--rekey", str(v3), "--out", str(tmp_path / "ok.tar.xz"), "--verify", "1"]) == 0
    _archive(v3, {f"{key_of(spec, None, 3)}.json": {"spec": spec, "result": {**result, "r_error_m": 1.0}}})
    with pytest.raises(SystemExit, match="nothing written"):
        pc.main(["--rekey", str(v3), "--out", str(tmp_path / "bad.tar.xz"), "--verify", "1"])
    assert not (tmp_path / "bad.tar.xz").exists()


def test_a_spec_that_names_a_third_party_plugin_keys_on_its_version(monkeypatch):
    """Built-ins add nothing to a key (the canary runs them); a plugin from another distribution
    adds its distribution and version, so upgrading it cannot serve the old version's runs."""
    from dsa.experiments import sweep
    from dsa.protocol import plugins

    spec = {"scenario": "convergence", "robots": 4, "seed": 1, "behaviour": "rw", "adversary": ["1:spoof"]}
    assert sweep.spec_plugins(spec) == []
    reg = plugins.registry("behaviour")
    real = reg.info("rw")
    fake = {"rw": type(real)("rw", "behaviour", "dsa-elsewhere", "2.0", real.value)}
    monkeypatch.setattr(reg, "info", lambda name: fake.get(name) or real)
    assert sweep.spec_plugins(spec) == [["behaviour", "rw", "dsa-elsewhere", "2.0"]]
    k2 = sweep.spec_key(spec, digest="0" * 16)
    fake["rw"] = type(real)("rw", "behaviour", "dsa-elsewhere", "2.1", real.value)
    assert sweep.spec_key(spec, digest="0" * 16) != k2
