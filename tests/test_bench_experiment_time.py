"""bench/experiment_time.py: where each run's length comes from, how the sample is drawn, and
the projection's arithmetic (its figures are the benchmark's output, not asserted here)."""

from __future__ import annotations

import json
import random
import statistics

import pytest

from bench.experiment_time import HZ, measure, plan, project, sample
from dsa.experiments.canary import canary_digest
from dsa.experiments.registry import EXPERIMENTS
from dsa.experiments.sweep import spec_key


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """density's quick preset (5, 10, 20 robots x seeds 1-3) with three runs cached: robots 5
    seeds 1 and 2 (100 and 200 ticks), robots 20 seed 1 skipped (does not fit)."""
    d = tmp_path_factory.mktemp("cache")
    digest = canary_digest()
    specs = EXPERIMENTS["density"].specs(EXPERIMENTS["density"].grid("quick"))
    for spec in specs:
        rec = None
        if spec["robots"] == 5 and spec["seed"] in (1, 2):
            rec = {"spec": spec, "result": {"ticks": 100 * spec["seed"], "cpu_s": 1.0}}
        elif spec["robots"] == 20 and spec["seed"] == 1:
            rec = {"spec": spec, "result": {"skipped": "does not fit"}}
        if rec is not None:
            (d / f"{spec_key(spec, digest=digest)}.json").write_text(json.dumps(rec))
    return d


def test_each_runs_length_comes_from_the_cache_its_siblings_or_its_duration(cache):
    runs = plan(cache, "quick", ["density"])["density"]
    by = {(r["robots"], r["spec"]["seed"]): r for r in runs}
    assert len(runs) == 9
    assert [by[5, s]["ticks"] for s in (1, 2, 3)] == [100, 200, 150.0]
    assert [by[5, s]["source"] for s in (1, 2, 3)] == ["cache", "cache", "siblings"]
    assert by[20, 1]["source"] == "skipped" and by[20, 1]["ticks"] == 0
    assert by[20, 2]["ticks"] == 0  # its grid point's only cached seed did not fit
    duration = by[10, 1]["spec"]["duration"]
    assert all(by[10, s]["source"] == "duration" and by[10, s]["ticks"] == duration * HZ for s in (1, 2, 3))


def test_the_sample_is_drawn_in_proportion_to_robot_ticks_and_skips_empty_points(cache):
    runs = plan(cache, "quick", ["density"])
    picks = sample(runs, {"*": 400}, random.Random(3))
    assert len(picks) == 400
    sizes = [r["robots"] for _, r in picks]
    assert 20 not in sizes  # no robot-ticks: never drawn
    # robot-ticks: 5 robots x 450 ticks against 10 robots x 3 x 18000: about 1 draw in 240 at 5
    assert sizes.count(10) > 390


def test_the_projection_is_robot_ticks_times_the_mean_cost_with_its_interval():
    runs = {"a": [{"robots": 10, "ticks": 1000.0, "source": "cache", "spec": {}}] * 4,
            "b": [{"robots": 2, "ticks": 500.0, "source": "duration", "spec": {}}]}
    costs = {"a": [10.0, 12.0, 14.0], "b": [20.0]}
    pj = project(runs, costs, workers=2)
    a, b = pj["experiments"]["a"], pj["experiments"]["b"]
    assert a["cpu_h"] * 3600 == pytest.approx(40_000 * 12.0e-6)
    assert a["cpu_h_se"] * 3600 == pytest.approx(40_000 * statistics.stdev([10, 12, 14]) / 3 ** 0.5 * 1e-6)
    assert b["cpu_h_se"] == pytest.approx(b["cpu_h"])  # one sample: its whole value as the error
    total = (40_000 * 12.0 + 1000 * 20.0) * 1e-6
    longest = 10_000 * 20.0e-6  # the most robot-ticks of one run at the dearest experiment's cost
    assert pj["cpu_h"] * 3600 == pytest.approx(total)
    assert pj["wall_h"] * 3600 == pytest.approx(total / 2 + longest)
    lo, hi = pj["wall_h_ci95"]
    assert lo < pj["wall_h"] < hi


def test_a_sampled_run_reports_its_cpu_per_robot_tick():
    spec = dict(EXPERIMENTS["density"].specs(EXPERIMENTS["density"].grid("smoke"))[0], duration=2.0)
    r = measure(spec, 0.0, None)
    assert r["ticks"] == 2.0 * HZ and 0 < r["us_per_robot_tick"] < 10_000
