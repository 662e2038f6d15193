"""Run files and provenance (deploy/config.py): `--config FILE` with command-line overrides, a
rerun from metrics.json bit for bit, `dsa experiment FILE.toml`, the cache key's code
fingerprint, and an --out folder that is never overwritten without --overwrite."""

from __future__ import annotations

import csv
import importlib.metadata
import json
import shutil
from pathlib import Path

import pytest

import dsa
from dsa.cli import build_parser, main
from dsa.cli.run_flags import settings_from_args
from dsa.config import code_fingerprint, read_run_file, result_sources
from dsa.protocol.errors import SettingsError
from dsa.settings import SETTING_NAMES
from tests.cli_helpers import run_cli
from tests.zenoh_helpers import WALL_CLOCK

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
QUIET = ["--no-rrd", "--viewer", "none", "--no-progress"]
RUN_FILE = """\
# a run written down: any setting by its keyword name
robots = 4
arena = 3.0
duration = 6.0
seed = 2
t_message = 0.2
radio_loss = 0.1
adversary = ["3:noisy:1"]
"""


def _settings(*argv: str):
    return settings_from_args(build_parser().parse_args(list(argv)))


def test_config_file_gives_the_settings_and_the_command_line_overrides_it(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text(RUN_FILE)
    s = _settings("sim", "--config", str(f))
    assert s == dsa.settings(**read_run_file(f)[0]) == dsa.settings(robots=4, arena=3.0, duration=6.0, seed=2,
                                                                    t_message=0.2, radio_loss=0.1, adversary=["3:noisy:1"])
    s = _settings("sim", "--config", str(f), "--seed", "7", "--eager")
    assert s.seed == 7 and s.firmware.eager and s.firmware.t_message == 0.2 and s.duration == 6.0
    # a flag given at its default value still overrides: given, not merely different
    s = _settings("sim", "--config", str(f), "--robots", "10", "--t-message", "0.1", "--adversary", "1:spoof")
    assert s.world.n_robots == 10 and s.firmware.t_message == 0.1 and s.world.adversaries == ((1, "spoof"),)
    assert _settings("run", "--config", str(f), "--duration", "9").duration == 9.0  # dsa run takes it too
    assert _settings("sim").duration == 180.0  # no file: the defaults


@pytest.mark.parametrize("command", ["sim", "run", "world"])
def test_every_run_flag_says_when_it_was_given(command):
    """A flag that did not note itself would be overridden by the file even when given."""
    from dsa.cli.run_flags import given_settings

    parser = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    flags = {a.dest: a for a in parser._actions if a.dest in SETTING_NAMES}
    assert set(flags) == set(SETTING_NAMES)
    for dest, action in flags.items():
        value = str(next(iter(action.choices))) if action.choices else "1:spoof" if dest == "adversary" else "1"
        argv = [action.option_strings[0], *([] if action.nargs == 0 else [value])]
        assert given_settings(parser.parse_args(argv)) == {dest}, dest
    assert given_settings(parser.parse_args([])) == set()


@pytest.mark.parametrize("text, says", [
    ("robot = 4\n", "unknown setting 'robot' in {f}: did you mean 'robots'?"),
    ("t-message = 0.2\n", "unknown setting 't-message' in {f}: did you mean 't_message'?"),
    ("robots = 'ten'\n", "--robots must be a whole number, not 'ten'"),
    ("robots = 0\n", "--robots must be from 1"),
    ("robots = \n", "not valid TOML"),
    ("[radio]\nloss = 0.1\n", "unknown setting 'radio' in {f}: did you mean 'radio_loss'?"),
])
def test_a_bad_run_file_is_one_line_naming_the_key(tmp_path, text, says):
    f = tmp_path / "run.toml"
    f.write_text(text)
    code, out, err = run_cli(["sim", "--config", str(f)])
    assert code == 2 and out == "", err
    assert len(err.strip().splitlines()) == 1 and says.format(f=f) in err, err


@pytest.mark.parametrize("name", ["missing.toml", "dir", "run.yaml"])
def test_a_run_file_that_is_not_there_or_not_one_is_one_line(tmp_path, name):
    (tmp_path / "dir").mkdir()
    (tmp_path / "run.yaml").write_text("robots: 4\n")
    code, _, err = run_cli(["sim", "--config", str(tmp_path / name)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "run file" in err, err


def _sim(tmp_path: Path, out: str, *argv: str) -> dict:
    code, stdout, err = run_cli(["sim", *argv, "--out", str(tmp_path / out), "--json", *QUIET],
                                real=("dsa.runners.inprocess.run_inprocess",))
    assert code == 0, err
    return json.loads(stdout)


def _without_wall_clock(path: Path) -> str:
    m = json.loads(path.read_text())
    return json.dumps({k: v for k, v in m.items() if k not in WALL_CLOCK}, indent=2)


def test_metrics_json_records_the_config_and_reruns_bit_for_bit(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text(RUN_FILE)
    first = _sim(tmp_path, "a", "--config", str(f), "--comms-dwell", "0.5", "--reanchor", "belief")
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert {k: v for k, v in m.items() if k not in WALL_CLOCK} == {k: v for k, v in first.items() if k not in WALL_CLOCK}
    assert list(m["config"]) == list(SETTING_NAMES)  # every setting by name, resolved
    assert m["config"]["comms_dwell"] == 0.5 and m["config"]["reanchor"] == "belief" and m["config"]["behaviour"] == "rw"
    prov = m["provenance"]
    assert prov["version"] == importlib.metadata.version("dsa-swarm") and prov["code"] == code_fingerprint()
    assert isinstance(prov["plugins"], dict)
    _sim(tmp_path, "b", "--config", str(tmp_path / "a" / "metrics.json"))
    for name in ("timeseries.csv", "robots.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert _without_wall_clock(tmp_path / "a" / "metrics.json") == _without_wall_clock(tmp_path / "b" / "metrics.json")
    # and from Python: the same settings
    assert dsa.Result.load(tmp_path / "a").settings == _settings("sim", "--config", str(tmp_path / "a" / "metrics.json"))


def test_a_rerun_by_other_code_says_so(tmp_path, capsys):
    m = {"config": {"robots": 2, "duration": 1.0}, "provenance": {"version": "0.0.1", "code": "0" * 16}}
    (tmp_path / "metrics.json").write_text(json.dumps(m))
    s = _settings("sim", "--config", str(tmp_path / "metrics.json"))
    assert s.world.n_robots == 2
    assert "recorded by other code" in capsys.readouterr().err
    (tmp_path / "metrics.json").write_text(json.dumps({**m, "config_exact": False}))
    with pytest.raises(SettingsError, match="would not rerun it"):
        _settings("sim", "--config", str(tmp_path / "metrics.json"))


def test_out_holding_an_earlier_run_is_refused_before_the_run_unless_overwrite(tmp_path, monkeypatch):
    _sim(tmp_path, "o", "--robots", "2", "--duration", "1")
    before = (tmp_path / "o" / "metrics.json").read_bytes()
    ran = []
    monkeypatch.setattr("dsa.runners.inprocess.World", lambda *a, **k: ran.append(1))
    code, _, err = run_cli(["sim", "--robots", "2", "--duration", "1", "--out", str(tmp_path / "o"), *QUIET],
                           real=("dsa.runners.inprocess.run_inprocess",))
    assert code == 2 and ran == []
    assert err.strip().splitlines() == [f"dsa sim: --out {tmp_path / 'o'} holds an earlier run's results (metrics.json, "
                                        "timeseries.csv, robots.csv): choose another --out, or pass --overwrite to "
                                        "replace them"]
    assert (tmp_path / "o" / "metrics.json").read_bytes() == before
    code, _, _ = run_cli(["run", "--robots", "2", "--out", str(tmp_path / "o")])  # dsa run refuses it too
    assert code == 2
    monkeypatch.undo()
    _sim(tmp_path, "o", "--robots", "2", "--duration", "2", "--overwrite")
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["duration_s"] == 2.0
    (tmp_path / "empty").mkdir()
    _sim(tmp_path, "empty", "--robots", "2", "--duration", "1")  # an empty folder is no earlier run


# --- the cache key -----------------------------------------------------------------------------


def test_the_code_fingerprint_changes_with_any_source_under_agent(tmp_path):
    here = result_sources()
    names = [n for n, _ in here]
    assert names == sorted(names) and "agent/firmware.py" in names and "world/core.py" in names
    assert "protocol/wire.py" in names and "settings.py" in names and "runners/inprocess.py" in names
    copy = tmp_path / "dsa"
    for name, path in here:
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, copy / name)
    plugins = {"dsa-swarm": "0.1.0"}
    assert code_fingerprint(result_sources(copy), plugins) == code_fingerprint(here, plugins)  # names, not paths
    firmware = copy / "agent" / "firmware.py"
    firmware.write_text(firmware.read_text() + "\n# a comment changes the bytes\n")
    changed = code_fingerprint(result_sources(copy), plugins)
    assert changed != code_fingerprint(here, plugins)
    (copy / "agent" / "new_module.py").write_text("X = 1\n")
    assert code_fingerprint(result_sources(copy), plugins) != changed  # a new file counts
    assert code_fingerprint(here, {**plugins, "dsa-spin": "0.2.0"}) != code_fingerprint(here, plugins)  # a plugin


# --- dsa experiment FILE.toml ------------------------------------------------------------------

SWEEP_FILE = """\
name = "tiny"
title = "r_error against t_message"
seeds = 2

[settings]
robots = 4
arena = 3.0
duration = 3.0

[grid]
t_message = [0.1, 0.5]

[[figure]]
metric = "r_error_m"
x = "t_message"

[[figure]]
metric = "bandwidth_bytes_per_s_per_robot"
x = "t_message"
log_x = true
"""


def _experiment(tmp_path: Path, f: Path, *extra: str) -> tuple[int, dict]:
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["experiment", str(f), "--workers", "1", "--cache", str(tmp_path / "cache"), "--out",
                     str(tmp_path / "out"), "--json", *extra])
    return code, json.loads(out.getvalue()) if code == 0 else {}


def test_a_sweep_file_writes_csv_png_and_summary_and_a_rerun_is_all_cache_hits(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(SWEEP_FILE)
    code, res = _experiment(tmp_path, f)
    assert code == 0 and res["runs"] == res["of"] == 4 and res["cached"] == 0 and res["failed"] == 0
    d = tmp_path / "out" / "tiny"
    rows = list(csv.DictReader((d / "sweep.csv").open()))
    assert [(r["t_message"], r["seed"]) for r in rows] == [("0.1", "1"), ("0.1", "2"), ("0.5", "1"), ("0.5", "2")]
    assert all(r["r_error_m"] for r in rows)
    assert (d / "sweep.png").read_bytes()[:8] == PNG_MAGIC
    summary = list(csv.DictReader((d / "sweep-summary.csv").open()))
    assert [(s["metric"], s["t_message"], s["n"]) for s in summary] == [
        ("r_error_m", "0.1", "2"), ("r_error_m", "0.5", "2"),
        ("bandwidth_bytes_per_s_per_robot", "0.1", "2"), ("bandwidth_bytes_per_s_per_robot", "0.5", "2")]
    assert {"median", "low", "high", "mean", "sd", "runs"} <= set(summary[0])
    assert "r_error_m: t_message=0.1 median" in res["ours"] and "[95 % CI" in res["ours"]
    row = next(line for line in (d / "results.md").read_text().splitlines() if "<!-- dsa-experiment:tiny:sweep -->" in line)
    assert f"`dsa experiment {f}`" in row and "[PNG](sweep.png)" in row
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.json")}
    assert len(stamps) == 4
    code, res = _experiment(tmp_path, f)
    assert code == 0 and res["cached"] == 4 and res["runs"] == 4
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.json")} == stamps  # nothing ran
    code, res = _experiment(tmp_path, f, "--cached-only", "--seeds", "3")
    assert code == 0 and res["runs"] == 4 and res["of"] == 6


def test_a_sweep_file_shares_its_runs_with_dsa_sweep(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(SWEEP_FILE)
    assert _experiment(tmp_path, f)[0] == 0
    sw = dsa.sweep({"robots": 4, "arena": 3.0, "duration": 3.0}, grid={"t_message": [0.1, 0.5]}, seeds=2,
                   cache=tmp_path / "cache", cached_only=True)
    assert len(sw) == 4


@pytest.mark.parametrize("text, says", [
    ("nmae = 'x'\n", "unknown key 'nmae': did you mean 'name'?"),
    ("name = 'a/b'\nseeds = 1\n", "name = \"...\" names the sweep"),
    ("name = 'x'\n", "say how many seeds"),
    ("name = 'x'\nseeds = 1\n[settings]\nrobot = 4\n", "unknown setting 'robot': did you mean 'robots'?"),
    ("name = 'x'\nseeds = 1\n[grid]\nt_mesage = [0.1]\n", "unknown setting 't_mesage' in the grid: did you mean 't_message'?"),
    ("name = 'x'\nseeds = 1\n[grid]\nrobots = [4, 0]\n", "--robots must be from 1 to 65536 (ids fit the wire's 16-bit "
                                                         "field), not 0 (grid cell robots=0)"),
    ("name = 'x'\nseeds = 1\n[grid]\nrobots = [4]\n[[figure]]\nmetric = 't_conv_s'\nx = 'robot'\n",
     "x = 'robot' is not an axis of [grid]: did you mean 'robots'?"),
    ("name = 'x'\nseeds = 1\n[grid]\nrobots = [4]\n[[figure]]\nmetric = 't_conv_s'\nx = 'robots'\ncolour = 'red'\n",
     "[[figure]] has no key 'colour'"),
])
def test_a_bad_sweep_file_is_one_line_before_anything_runs(tmp_path, text, says):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    code, _, err = run_cli(["experiment", str(f), "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")])
    assert code == 2 and len(err.strip().splitlines()) == 1 and says in err, err
    assert not (tmp_path / "cache").exists()


def test_a_sweep_file_has_no_presets(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(SWEEP_FILE)
    code, _, err = run_cli(["experiment", str(f), "--preset", "full", "--cache", str(tmp_path / "c")])
    assert code == 2 and "drop --preset full" in err


def test_a_metric_no_run_reports_names_the_closest(tmp_path):
    f = tmp_path / "tiny.toml"
    f.write_text(SWEEP_FILE.replace('metric = "r_error_m"', 'metric = "r_error"'))
    code, _, err = run_cli(["experiment", str(f), "--workers", "1", "--cache", str(tmp_path / "c"), "--out",
                            str(tmp_path / "out")], real=("dsa.runners.inprocess.run_inprocess",))
    assert code == 2 and "no run reports a figure 'r_error': did you mean 'r_error_m'?" in err, err
