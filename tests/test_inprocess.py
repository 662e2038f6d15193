"""The in-process runner and `dsa sim`: determinism, convergence, outputs, clear failures."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings
from tests.cli_helpers import run_cli

RUNNER = "dsa.runners.inprocess.run_inprocess"  # the arena and carrier checks are its first step

REQUIRED = ("robots", "arena_m", "duration_s", "seed", "t_message_s", "comms_dwell_s", "eager", "t_conv_s",
            "t_settle_s", "r_error_m", "bandwidth_bytes_per_s_per_robot", "flops_per_s_per_robot",
            "proxy_after_conv_fraction", "wall_s", "rtf")
WALL_CLOCK = {"wall_s", "rtf", "cpu_s", "rtf_cpu"}


def _dsa(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dsa.cli", *args], capture_output=True, text=True,
                          timeout=300, check=check)


def test_same_seed_same_results_twice_different_seed_differs():
    a = run_inprocess(make_settings(duration=20, seed=7))
    b = run_inprocess(make_settings(duration=20, seed=7))
    c = run_inprocess(make_settings(duration=20, seed=8))
    sa, sb, sc = a.summary(), b.summary(), c.summary()
    for k in WALL_CLOCK:
        sa.pop(k), sb.pop(k), sc.pop(k)
    assert sa == sb
    assert sa != sc
    ra, rb = a.world.robot_rows(), b.world.robot_rows()
    for col in ra:
        np.testing.assert_array_equal(ra[col], rb[col])
    assert [fw.export_graph() for fw in a.firmware.values()] == [fw.export_graph() for fw in b.firmware.values()]


def test_ten_robots_in_a_5m_arena_converge():
    """The paper's setting converges: r_error falls from metres to below 2 sigma_position."""
    r = run_inprocess(make_settings(duration=150, seed=2))
    s = r.summary()
    rs = r.world.r_error_series()
    assert rs[0] > 0.5
    assert s["t_conv_s"] is not None and s["t_conv_s"] < 150
    assert np.median(rs[-600:]) < 0.05
    # the paper's 'few hundred' bytes and flops per second per robot
    assert 50 < s["bandwidth_bytes_per_s_per_robot"] < 2000
    assert 50 < s["flops_per_s_per_robot"] < 2000


def test_sim_json_is_one_object_with_the_required_fields(tmp_path):
    out = tmp_path / "run"
    graph = tmp_path / "graph.json"
    p = _dsa("sim", "--duration", "12", "--seed", "3", "--json", "--out", str(out), "--export-graph", str(graph))
    obj = json.loads(p.stdout)  # exactly one JSON object: json.loads would fail on anything else
    for k in REQUIRED:
        assert k in obj, k
    assert obj["robots"] == 10 and obj["seed"] == 3 and obj["duration_s"] == 12
    assert json.loads((out / "metrics.json").read_text())["t_conv_s"] == obj["t_conv_s"]
    g = json.loads(graph.read_text())
    assert len(g["robots"]) == 10 and g["robots"][0]["variables"] and g["robots"][0]["factors"]


def test_robots_csv_lets_anyone_recompute_r_error(tmp_path):
    out = tmp_path / "run"
    _dsa("sim", "--duration", "10", "--seed", "4", "--out", str(out))
    ts = list(csv.DictReader((out / "timeseries.csv").open()))
    rows = list(csv.DictReader((out / "robots.csv").open()))
    by_t: dict[str, list] = {}
    for r in rows:
        by_t.setdefault(r["t"], []).append(r)
    checked = 0
    for sample in ts[1:]:
        rs = by_t[sample["t"]]
        o = np.array([[float(r["gt_x"]) - float(r["est_x"]), float(r["gt_y"]) - float(r["est_y"])] for r in rs])
        r_error = np.mean(np.linalg.norm(o - o.mean(0), axis=1))
        assert r_error == pytest.approx(float(sample["r_error"]), abs=1e-9)
        checked += 1
    assert checked > 50


def test_impossible_settings_fail_at_start_in_a_real_process():
    p = _dsa("sim", "--robots", "200", "--arena", "2", check=False)
    assert p.returncode == 2
    err = p.stderr.strip()
    assert "arena" in err and len(err.splitlines()) == 1, err
    assert p.stdout == ""


@pytest.mark.parametrize("args,needle", [
    (("--robots", "200", "--arena", "2"), "arena"),
    (("--scenario", "nonsense"), "unknown scenario 'nonsense'"),
    (("--shapes", "circle,triangle", "--scenario", "shapes"), "unknown shape 'triangle'"),
    (("--duration", "-1"), "--duration"),
])
def test_impossible_settings_fail_at_start_with_one_line(args, needle):
    code, out, err = run_cli(["sim", "--duration", "5", *args], real=(RUNNER,))
    assert code == 2, (code, err)
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert out == ""
