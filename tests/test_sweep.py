"""The sweep runner: resumes from its cache, survives failing runs, writes atomically, stops
cleanly on Ctrl-C, and gives the same results on Dask as on local processes."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dsa.experiments import sweep
from dsa.experiments.sweep import load_cached, results_only, run_one, run_sweep, spec_key
from tests.zenoh_helpers import alive, children_of, wait_for

WALL_CLOCK = ("wall_s", "rtf", "cpu_s", "rtf_cpu")


def _count(spec: dict) -> dict:
    """A cheap run that leaves one marker file per call (visible across processes)."""
    Path(spec["dir"], f"call-{spec['x']}-{os.getpid()}-{time.monotonic_ns()}").touch()
    if spec.get("fail") == spec["x"]:
        raise ValueError(f"run {spec['x']} fails on purpose")
    return {"y": spec["x"] ** 2}


def _calls(d: Path) -> int:
    return len(list(d.glob("call-*")))


def _specs(d: Path, n: int = 5, **kw) -> list[dict]:
    return [{"dir": str(d), "x": i, **kw} for i in range(n)]


@pytest.mark.parametrize("workers", [1, 2])
def test_rerun_resumes_from_cache_and_executes_nothing(tmp_path, workers):
    calls = tmp_path / "calls"
    calls.mkdir()
    specs = _specs(calls)
    first = run_sweep(specs, tmp_path / "cache", workers=workers, fn=_count, progress=False)
    assert _calls(calls) == 5
    assert [r["result"]["y"] for r in first] == [0, 1, 4, 9, 16]  # in spec order
    second = run_sweep(specs, tmp_path / "cache", workers=workers, fn=_count, progress=False)
    assert _calls(calls) == 5  # nothing ran again
    assert second == first
    # one more spec: only it runs
    run_sweep(_specs(calls, 6), tmp_path / "cache", workers=workers, fn=_count, progress=False)
    assert _calls(calls) == 6


def test_a_failing_run_is_recorded_and_the_others_succeed(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    specs = _specs(calls, fail=2)
    recs = run_sweep(specs, tmp_path / "cache", workers=2, fn=_count, progress=False)
    assert len(recs) == 5
    assert "ValueError: run 2 fails on purpose" in recs[2]["error"]
    assert "Traceback" in recs[2]["traceback"]
    assert [r["y"] for r in results_only(recs)] == [0, 1, 9, 16]
    assert load_cached(tmp_path / "cache", specs[2])["error"] == recs[2]["error"]
    run_sweep(specs, tmp_path / "cache", workers=2, fn=_count, progress=False)
    assert _calls(calls) == 5  # a recorded failure is not retried by default
    run_sweep(specs, tmp_path / "cache", workers=2, fn=_count, progress=False, retry_failed=True)
    assert _calls(calls) == 6  # ...only on request, and only the failed one


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    cache.mkdir()
    target = cache / "k.json"

    def torn_dump(obj, fh):
        fh.write('{"spec": {"half')
        raise OSError("disk full")

    monkeypatch.setattr(sweep.json, "dump", torn_dump)
    with pytest.raises(OSError):
        sweep._write_atomic(target, {"spec": {}, "result": {}})
    assert list(cache.iterdir()) == []  # neither the target nor a temporary file
    monkeypatch.undo()
    sweep._write_atomic(target, {"spec": {}, "result": {"a": 1}})
    assert json.loads(target.read_text()) == {"spec": {}, "result": {"a": 1}}
    assert [p.name for p in cache.iterdir()] == ["k.json"]


def test_interrupt_keeps_finished_runs_and_records_no_failure(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()

    def fn(spec):
        if spec["x"] == 3:
            raise KeyboardInterrupt
        return _count(spec)

    with pytest.raises(KeyboardInterrupt):
        run_sweep(_specs(calls), tmp_path / "cache", workers=1, fn=fn, progress=False)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(files) == 3 and all(not f.startswith(".tmp") for f in files)
    recs = [json.loads((tmp_path / "cache" / f).read_text()) for f in files]
    assert all("result" in r for r in recs)


SIGINT_SCRIPT = textwrap.dedent("""
    import signal, sys, time
    # Ctrl-C as in a terminal: a shell without job control starts background jobs with SIGINT
    # ignored, and Python keeps an ignored SIGINT ignored; the test is of the sweep, not of that.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.path.insert(0, {root!r})
    from dsa.experiments.sweep import run_sweep

    def slow(spec):
        time.sleep(0.4)
        return {{"x": spec["x"]}}

    if __name__ == "__main__":
        print("ready", flush=True)
        run_sweep([{{"x": i}} for i in range(40)], {cache!r}, workers=2, fn=slow, progress=False)
""")


def test_ctrl_c_stops_the_pool_and_finished_results_stay(tmp_path):
    cache = tmp_path / "cache"
    script = tmp_path / "s.py"
    script.write_text(SIGINT_SCRIPT.format(root=str(Path(__file__).parents[1]), cache=str(cache)))
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    assert p.stdout.readline().strip() == "ready"
    deadline = time.monotonic() + 300  # a loaded machine may take long to start the pool's workers
    while len(list(cache.glob("*.json"))) < 2:
        assert time.monotonic() < deadline, "the sweep finished no run in 300 s"
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)  # like Ctrl-C in a terminal: the whole process group
    t0 = time.monotonic()
    p.wait(timeout=30)
    assert time.monotonic() - t0 < 10  # the pool stopped, it did not run the remaining specs
    assert p.returncode != 0
    done = list(cache.glob("*.json"))
    assert 2 <= len(done) < 40
    assert not list(cache.glob(".tmp-*"))
    for f in done:
        assert "result" in json.loads(f.read_text())


def test_spec_key_is_canonical():
    assert spec_key({"a": 1, "b": 2}) == spec_key({"b": 2, "a": 1})
    assert spec_key({"a": 1}) != spec_key({"a": 2})


def test_run_one_stops_at_convergence_with_the_same_t_conv():
    spec = {"scenario": "convergence", "seed": 1, "duration": 30.0, "robots": 4, "arena": 2.0}
    full = run_one(spec)
    early = run_one({**spec, "stop": "conv"})
    assert full["t_conv_s"] is not None and not full["stopped_early"]
    assert early["stopped_early"] and early["t_conv_s"] == full["t_conv_s"]
    assert early["simulated_s"] < full["simulated_s"]
    assert early["simulated_s"] - early["t_conv_s"] <= 1.0 + 1e-9
    assert len(early["t_met_half_s"]) == 4


def test_run_one_skips_impossible_runs_and_keeps_timeseries():
    r = run_one({"scenario": "convergence", "robots": 40, "arena": 2.0, "duration": 5.0, "skip_impossible": True})
    assert "do not fit" in r["skipped"]
    r = run_one({"scenario": "convergence", "robots": 4, "arena": 2.0, "duration": 3.0,
                 "timeseries": {"every_s": 1.0, "columns": ["t", "r_error"]}, "rows_every_s": 1.0})
    assert r["timeseries"]["t"] == [0.0, 1.0, 2.0]
    assert len(r["robot_rows"]["id"]) == 3 * 4


def test_dask_local_cluster_gives_the_same_results_as_processes(tmp_path):
    distributed = pytest.importorskip("distributed")
    specs = [{"scenario": "convergence", "seed": s, "duration": 3.0, "robots": 4, "arena": 2.0} for s in (1, 2)]
    local = results_only(run_sweep(specs, tmp_path / "p", workers=2, progress=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = results_only(run_sweep(specs, tmp_path / "d", executor="dask", dask_address=client, progress=False))
    assert len(local) == len(remote) == 2
    for a, b in zip(local, remote):
        for k in WALL_CLOCK:
            a.pop(k, None), b.pop(k, None)
        assert a == b
    # the two caches hold the same keys: either executor resumes the other's sweep
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == sorted(p.name for p in (tmp_path / "d").iterdir())


def test_unknown_executor_is_a_one_line_error(tmp_path):
    from dsa.protocol.errors import SettingsError

    with pytest.raises(SettingsError, match="unknown executor"):
        run_sweep([{"x": 1}], tmp_path, executor="ray", fn=_count, progress=False)


def test_behaviour_revision_changes_only_that_behaviours_keys(monkeypatch):
    """A KE fix must invalidate cached KE runs and leave RW, SF and convergence runs valid."""
    from dsa.experiments import sweep

    rw = {"scenario": "logistics", "behaviour": "rw", "seed": 1}
    ke = {"scenario": "logistics", "behaviour": "ke", "seed": 1}
    ke_by_scenario = {"scenario": "logistics", "seed": 1}
    conv = {"scenario": "convergence", "seed": 1}
    before = {name: spec_key(s) for name, s in
              {"rw": rw, "ke": ke, "ke_scen": ke_by_scenario, "conv": conv}.items()}
    monkeypatch.setitem(sweep.BEHAVIOUR_REVISIONS, "ke", sweep.BEHAVIOUR_REVISIONS.get("ke", 1) + 1)
    assert spec_key(rw) == before["rw"]
    assert spec_key(conv) == before["conv"]
    assert spec_key(ke) != before["ke"]
    assert spec_key(ke_by_scenario) != before["ke_scen"]
    # revision 1 adds nothing to the key: runs cached before revisions existed stay valid
    monkeypatch.setitem(sweep.BEHAVIOUR_REVISIONS, "rw", 1)
    assert spec_key(rw) == before["rw"]


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the process tree from /proc")
def test_sigterm_to_dsa_experiment_stops_its_workers(tmp_path):
    """`kill PID` (a scheduler's stop) on the parent alone must not orphan the pool's workers."""
    cmd = [sys.executable, "-m", "dsa.cli", "experiment", "density", "--preset", "smoke",
           "--set", "duration=3000", "--workers", "2", "--cache", str(tmp_path / "cache"),
           "--out", str(tmp_path / "out")]
    p = subprocess.Popen(cmd, cwd=Path(__file__).parents[1], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        def started() -> bool:
            assert p.poll() is None, p.communicate()[1]
            return len(children_of(p.pid)) >= 2

        wait_for(started, 300, "the pool's two workers")  # a loaded machine may take long to start them
        workers = children_of(p.pid)
        p.send_signal(signal.SIGTERM)  # the parent only, as `kill` does
        _, err = p.communicate(timeout=60)
        assert p.returncode == 143, err
        assert "interrupted" in err
        wait_for(lambda: not any(alive(w) for w in workers), 30, "the workers to end with their parent")
        assert not list((tmp_path / "cache").glob("*.json"))  # both 3000-s runs were stopped, not finished
    finally:  # whatever failed, nothing of the run's session is left behind
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()
