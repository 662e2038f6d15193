"""The Python API (deploy/api.py, deploy/result.py): settings from keywords with the CLI's
messages, a short run's figures and columns, saving as `--out` does, sweeps with intervals,
and a package root that imports nothing until asked."""

from __future__ import annotations

import ast
import json
import math
import re
import subprocess
import sys
import types

import numpy as np
import pytest

import dsa
from dsa.protocol.errors import SettingsError
from dsa.settings import SETTING_NAMES, make_settings, options_of
from dsa.world.metrics import ROBOT_COLUMNS, TIMESERIES_COLUMNS
from tests.cli_helpers import run_cli
from tests.zenoh_helpers import ROOT, WALL_CLOCK

SHORT = {"robots": 4, "arena": 3.0, "duration": 5.0, "seed": 2}


@pytest.fixture(scope="module")
def short_run() -> dsa.Result:
    return dsa.simulate(dsa.settings(**SHORT))


def test_settings_from_keywords_are_make_settings_with_the_sims_duration():
    s = dsa.settings(robots=4, arena=3.0, t_message=0.2, radio_loss=0.1, adversary="1:spoof")
    assert s == make_settings(robots=4, arena=3.0, t_message=0.2, radio_loss=0.1, adversary=["1:spoof"], duration=180.0)
    assert dsa.settings().duration == 180.0  # `dsa sim`'s default, not make_settings' 60 s
    assert dsa.settings(robots=np.int64(4), arena=3).world.arena == 3.0  # numpy ints; ints where floats go
    import dsa.settings as module

    assert module is dsa.settings and module(robots=4) == dsa.settings(robots=4)  # the module is callable


def test_every_setting_is_written_back_and_rebuilds_the_same_settings():
    s = dsa.settings(scenario="shapes", robots=12, arena=3.0, shapes="circle:r_in=1.5,wavy", shape_interval=10,
                     radio_latency=0.05, adversary=["2:noisy:1"], defence="robust", physics="authors", seed=4)
    config, exact = options_of(s)
    assert list(config) == list(SETTING_NAMES) and exact
    assert dsa.settings(**config) == s
    assert config["behaviour"] == "sf" and config["carriers"] == 0  # resolved: the scenario's, written down


@pytest.mark.parametrize("kw, argv", [
    ({"robots": 0}, ["--robots", "0"]),
    ({"seed": -1}, ["--seed", "-1"]),
    ({"scenario": "nonsense"}, ["--scenario", "nonsense"]),
    ({"behaviour": "xx"}, ["--behaviour", "xx"]),
    ({"duration": -1}, ["--duration", "-1"]),
    ({"duration": 1e12}, ["--duration", "1e12"]),
    ({"scenario": "shapes", "shapes": "circle,triangle"}, ["--scenario", "shapes", "--shapes", "circle,triangle"]),
    ({"adversary": ["x:spoof"]}, ["--adversary", "x:spoof"]),
    ({"physics": "moon"}, None),
])
def test_keyword_errors_are_the_clis_one_line_messages(kw, argv):
    with pytest.raises(SettingsError) as exc:
        dsa.settings(**kw)
    msg = str(exc.value)
    assert "\n" not in msg
    if argv is not None:
        code, _out, err = run_cli(["sim", *argv])
        assert code == 2 and err.strip() == f"dsa sim: {msg}"


@pytest.mark.parametrize("kw, says", [
    ({"robot": 4}, "unknown setting 'robot': did you mean 'robots'?"),
    ({"t-message": 0.1}, "did you mean 't_message'?"),
    ({"radio_los": 0.1}, "did you mean 'radio_loss'?"),
    ({"robots": "ten"}, "--robots must be a whole number, not 'ten'"),
    ({"robots": 2.5}, "--robots must be a whole number"),
    ({"eager": 1}, "--eager must be true or false"),
    ({"arena": True}, "--arena must be a number"),
    ({"arena": None}, "--arena needs a value"),
])
def test_unknown_names_and_wrong_types_are_one_line(kw, says):
    with pytest.raises(SettingsError, match=re.escape(says)):
        dsa.settings(**kw)


def test_a_short_run_gives_figures_and_columns_whose_last_row_is_the_summary(short_run):
    r = short_run
    assert list(r.timeseries) == list(TIMESERIES_COLUMNS) and list(r.robots) == list(ROBOT_COLUMNS)
    ts = r.timeseries
    assert all(isinstance(a, np.ndarray) and len(a) == len(ts["t"]) for a in ts.values())
    assert ts["r_error"][-1] == r.r_error_m == r["r_error_m"]
    assert ts["bandwidth"][-1] == r.bandwidth_bytes_per_s_per_robot
    assert ts["flops"][-1] == r.flops_per_s_per_robot
    assert ts["t"][-1] <= r.simulated_s == 5.0
    rows = r.robots
    assert rows["id"].dtype == np.int64 and len(rows["id"]) == 4 * len(ts["t"])
    assert sorted(set(rows["id"].tolist())) == [0, 1, 2, 3]
    assert r.config == {**options_of(r.settings)[0]} and r.config["robots"] == 4
    assert r.to_dict()["provenance"]["version"] == dsa.__version__
    with pytest.raises(AttributeError, match="did you mean 't_conv_s'"):
        _ = r.t_conv
    assert "r_error final" in r.summary_table()


def test_save_writes_what_dsa_sim_out_writes_and_refuses_an_earlier_run(short_run, tmp_path):
    a = short_run.save(tmp_path / "api")
    argv = ["sim", *(x for k, v in SHORT.items() for x in (f"--{k}", str(v))), "--out", str(tmp_path / "cli"),
            "--no-rrd", "--viewer", "none", "--no-progress", "--json"]
    code, _out, err = run_cli(argv, real=("dsa.runners.inprocess.run_inprocess",))
    assert code == 0, err
    for name in ("timeseries.csv", "robots.csv"):
        assert (a / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    ours, theirs = (json.loads((d / "metrics.json").read_text()) for d in (a, tmp_path / "cli"))
    assert {k: v for k, v in ours.items() if k not in WALL_CLOCK} == {k: v for k, v in theirs.items() if k not in WALL_CLOCK}
    with pytest.raises(SettingsError, match=r"holds an earlier run's results .*overwrite=True"):
        short_run.save(a)
    short_run.save(a, overwrite=True)
    back = dsa.Result.load(a)
    assert back.metrics == json.loads((a / "metrics.json").read_text())
    for name, col in short_run.timeseries.items():
        np.testing.assert_array_equal(back.timeseries[name], col)  # NaN where NaN
    np.testing.assert_array_equal(back.robots["id"], short_run.robots["id"])
    assert back.settings == short_run.settings  # rebuilt from its config


def test_pandas_and_polars_are_optional(short_run, monkeypatch):
    for lib, method in (("pandas", short_run.to_pandas), ("polars", short_run.to_polars)):
        monkeypatch.setitem(sys.modules, lib, None)  # as if not installed
        with pytest.raises(ImportError, match=f"pip install {lib}"):
            method()
        monkeypatch.setitem(sys.modules, lib, types.SimpleNamespace(DataFrame=lambda cols: ("frame", cols)))
        kind, cols = method("robots")
        assert kind == "frame" and list(cols) == list(ROBOT_COLUMNS)


def test_the_package_root_is_lazy_and_valid_python_3_10():
    code = ("import sys, dsa.agent.firmware; "
            "print(sorted(m for m in sys.modules if m.startswith('dsa') and not m.startswith(('dsa.agent', 'dsa.protocol'))))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120, check=True)
    assert p.stdout.strip() == "['dsa']"  # nothing of the emulator: no dsa.api, dsa.world, dsa.settings
    ast.parse((ROOT / "deploy" / "__init__.py").read_text(), feature_version=(3, 10))
    assert {"settings", "simulate", "launch", "sweep", "Result", "SweepResult"} <= set(dir(dsa))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = dsa.nope


def test_launch_checks_its_keywords_before_any_process_starts(monkeypatch):
    monkeypatch.setattr("dsa.runners.launch.launch", lambda *a, **k: pytest.fail("launched"))
    with pytest.raises(SettingsError, match="did you mean 'agents_per_process'"):
        dsa.launch(dsa.settings(robots=2), agent_per_process=2)
    with pytest.raises(SettingsError, match="give RunSettings"):
        dsa.simulate({"robots": 2})


def test_sweep_runs_the_grid_with_intervals_and_a_rerun_is_cached(tmp_path):
    base = {"robots": 4, "arena": 3.0, "duration": 4.0}
    sw = dsa.sweep(base, grid={"t_message": [0.1, 0.5]}, seeds=2, cache=tmp_path / "cache", workers=1, progress=False)
    assert len(sw) == sw.n_specs == 4 and sw.failed == 0
    rows = sw.rows
    assert rows["t_message"].tolist() == [0.1, 0.1, 0.5, 0.5] and rows["seed"].tolist() == [1, 2, 1, 2]
    assert rows["r_error_m"].dtype == np.float64 and set(rows["status"].tolist()) <= {"ok", "not converged"}
    summ = sw.summary("r_error_m")
    assert summ["t_message"].tolist() == [0.1, 0.5] and summ["n"].tolist() == [2, 2] and summ["runs"].tolist() == [2, 2]
    for lo, med, hi in zip(summ["low"], summ["median"], summ["high"]):
        assert math.isnan(lo) or lo <= med <= hi
    with pytest.raises(SettingsError, match="did you mean 'r_error_m'"):
        sw.summary("r_error")
    files = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.json")}
    assert len(files) == 4
    # the same runs asked for as RunSettings: the same specs, all from the cache
    again = dsa.sweep(dsa.settings(**base), grid={"t_message": [0.1, 0.5]}, seeds=[1, 2], cache=tmp_path / "cache",
                      workers=1, progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.json")} == files
    assert again.records == sw.records
    cached = dsa.sweep(base, grid={"t_message": [0.1, 0.5, 1.0]}, seeds=2, cache=tmp_path / "cache", cached_only=True)
    assert len(cached) == 4 and cached.n_specs == 6


@pytest.mark.parametrize("kw, says", [
    ({"grid": {"robot": [4]}}, "did you mean 'robots'"),
    ({"grid": {"arena": 4.0}}, "needs a non-empty list"),
    ({"grid": {"arena": []}}, "needs a non-empty list"),
    ({"grid": {"robots": [4]}}, "'robots' is both a base setting and a grid axis"),
    ({"grid": {"n_window": [10, 0]}}, "n_window must be >= 2 (grid cell n_window=0)"),
    ({"grid": {"seed": [1]}}, "leave 'seed' out"),
    ({"seeds": 0}, "seeds must be at least 1"),
    ({"stop": "never"}, "unknown stop"),
])
def test_sweep_arguments_fail_before_anything_runs(tmp_path, kw, says):
    with pytest.raises(SettingsError, match=re.escape(says)):
        dsa.sweep({"robots": 4, "duration": 3.0}, **{"seeds": 1, "cache": tmp_path / "c", **kw})
    assert not (tmp_path / "c").exists()


@pytest.mark.e2e
def test_launch_over_zenoh_equals_simulate_bit_for_bit():
    s = dsa.settings(robots=3, duration=3.0, seed=5)
    a, b = dsa.launch(s), dsa.simulate(s)
    assert a.backend == "zenoh" and b.backend == "inprocess"
    for name in TIMESERIES_COLUMNS:
        np.testing.assert_array_equal(a.timeseries[name], b.timeseries[name])
    assert a.config == b.config and a.r_error_m == b.r_error_m
