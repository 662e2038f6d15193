"""`dsa bench apps` runs end to end, and its shapes runs are the experiment's (one cache)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from dsa.bench import apps as bench_apps
from dsa.cli.bench_flags import apps_flags
from dsa.experiments.registry import EXPERIMENTS
from dsa.experiments.shapes import shape_specs
from dsa.experiments.sweep import spec_key
from tests.zenoh_helpers import ROOT


def test_bench_apps_shape_runs_are_the_experiments_runs():
    parser = argparse.ArgumentParser()
    apps_flags(parser)
    args = parser.parse_args([])
    cfg = bench_apps._cfg(args)
    full = dict(EXPERIMENTS["shapes"].presets["full"])
    assert cfg["shape_seeds"] == full["seeds"] and cfg["shape_duration"] == full["duration"]
    ours = [spec_key(s) for s in bench_apps.shape_specs(cfg, args)]
    theirs = [spec_key(s) for s in shape_specs(full)]
    assert ours == theirs


def test_bench_apps_runs_end_to_end(tmp_path):
    p = subprocess.run([sys.executable, "-m", "dsa.cli", "bench", "apps", "--seeds", "1", "--shape-robots", "12",
                        "--shape-arena", "3", "--shape-duration", "6", "--shape-interval", "3",
                        "--logistics-duration", "5", "--workers", "1", "--cache", str(tmp_path / "cache"), "--json"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT, check=False)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert set(out) >= {"shapes", "logistics"}
    assert len(list((tmp_path / "cache").glob("*.json"))) == 1 + 2 * 2  # 1 shapes run, 2 speeds x rw/ke
