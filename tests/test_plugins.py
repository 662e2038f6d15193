"""Plugins (protocol/plugins.py, docs/plugins.md): found through entry points like the built-ins,
chosen by name in `dsa sim` and `dsa run`, and a bad one named in one line, the run stopped
with what it has kept.

The test plugins are a real distribution: a dist-info folder and a module in tmp_path, on
sys.path here (and on PYTHONPATH for the subprocesses), so the real discovery finds them.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dsa.protocol import plugins
from dsa.protocol.errors import PluginError, SettingsError

ROOT = Path(__file__).resolve().parent.parent

PLUGIN_SOURCE = '''
"""dsa-testplugins: one plugin of every kind, and bad ones (tests/test_plugins.py)."""
import math
import time

import numpy as np

from dsa.agent.adversaries import Adversary
from dsa.agent.behaviours import Behaviour
from dsa.world.radio import Radio
from dsa.world.scenario import Scenario


class Spin(Behaviour):
    """Circles at v_slow from a heading drawn once from the firmware's generator."""

    name = "spin"

    def __init__(self, p, rng):
        super().__init__(p, rng)
        self.heading = float(rng.uniform(-math.pi, math.pi))
        self.state = "spin"

    def command(self, s):
        self.heading += 0.02
        return self.p.v_slow * math.cos(self.heading), self.p.v_slow * math.sin(self.heading)


class Boom(Spin):
    def command(self, s):
        if s.t >= 0.5:
            raise ValueError("boom at half a second")
        return super().command(s)


class NotFinite(Spin):
    def command(self, s):
        return (math.nan, 0.0) if s.t >= 0.25 else super().command(s)


class TooFast(Spin):
    def command(self, s):
        return (2.0 * self.p.v_max, 0.0) if s.t >= 0.25 else super().command(s)


class Sleepy(Spin):
    """Stuck for SLEEP_S seconds once, at t = 0.2 s."""

    SLEEP_S = 30.0

    def command(self, s):
        if 0.2 <= s.t < 0.21:
            time.sleep(self.SLEEP_S)
        return super().command(s)


class Drowsy(Sleepy):
    SLEEP_S = 0.6


def disc(x, y, r=1.0):
    return np.hypot(x, y) < r


TINY = Scenario("tiny", "spinning robots placed 10 cm apart or more", behaviour="spin",
                defaults={"placement_gap": 0.1, "n_carriers": 0})


class DeafRadio(Radio):
    """Every packet is out of range."""

    def __init__(self, n):
        super().__init__(n)
        self.model = "deaf"
        self._nobody = np.zeros((n, n), dtype=bool)

    def send(self, src, tx, link, alive):
        super().send(src, tx, self._nobody, alive)


def deaf(p, seed):
    return DeafRadio(p.n_robots)


class Mute(Adversary):
    kind = "mute"

    def forge(self, pkt, kind, t):
        return None


class Crash(Adversary):
    kind = "crash"

    def forge(self, pkt, kind, t):
        if t >= 0.5:
            raise RuntimeError("forger crashed")
        return pkt


class AliveCount:
    columns = ("alive", "mean_x")

    def __init__(self, params):
        self.n = params.n_robots

    def __call__(self, truth):
        return {"alive": float(truth.alive.sum()), "mean_x": float(truth.positions[:, 0].mean())}


class BadMetric:
    columns = ("x",)

    def __init__(self, params):
        pass

    def __call__(self, truth):
        if truth.tick >= 12:
            raise ValueError("metric broke")
        return (0.0,)
'''

ENTRY_POINTS = {
    "dsa.behaviours": {"spin": "dsa_testplugins:Spin", "boom": "dsa_testplugins:Boom",
                       "notfinite": "dsa_testplugins:NotFinite", "toofast": "dsa_testplugins:TooFast",
                       "sleepy": "dsa_testplugins:Sleepy", "drowsy": "dsa_testplugins:Drowsy",
                       "broken": "dsa_testplugins_missing:Thing", "notone": "dsa_testplugins:TINY"},
    "dsa.scenarios": {"tiny": "dsa_testplugins:TINY"},
    "dsa.shapes": {"disc": "dsa_testplugins:disc"},
    "dsa.radio_models": {"deaf": "dsa_testplugins:deaf"},
    "dsa.adversaries": {"mute": "dsa_testplugins:Mute", "crash": "dsa_testplugins:Crash"},
    "dsa.metrics": {"alive_count": "dsa_testplugins:AliveCount", "bad_metric": "dsa_testplugins:BadMetric"},
}


def make_distribution(where: Path, name: str = "dsa-testplugins", version: str = "0.3.0",
                      entry_points: dict | None = None, source: str = PLUGIN_SOURCE) -> Path:
    """A distribution as pip would leave it: the module and its dist-info, in ``where``."""
    where.mkdir(parents=True, exist_ok=True)
    (where / "dsa_testplugins.py").write_text(source)
    info = where / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = []
    for group, eps in (ENTRY_POINTS if entry_points is None else entry_points).items():
        lines += [f"[{group}]", *(f"{k} = {v}" for k, v in eps.items()), ""]
    (info / "entry_points.txt").write_text("\n".join(lines))
    return where


def _forget_module() -> None:
    sys.modules.pop("dsa_testplugins", None)


@pytest.fixture
def installed(tmp_path):
    """dsa-testplugins 0.3.0 on sys.path (this process only), discovered afresh."""
    d = make_distribution(tmp_path / "site")
    sys.path.insert(0, str(d))
    _forget_module()
    plugins.refresh()
    try:
        yield d
    finally:
        sys.path.remove(str(d))
        _forget_module()
        plugins.refresh()


def env_with(*paths: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONHASHSEED="0")
    env["PYTHONPATH"] = os.pathsep.join([*map(str, paths), str(ROOT), env.get("PYTHONPATH", "")])
    return env


def dsa(*args: str, env: dict[str, str] | None = None, first: Path | None = None,
        timeout: float = 300) -> subprocess.CompletedProcess:
    """`dsa ARGS` in a subprocess; ``first``: a folder put first on the launcher's own sys.path
    only (its agents do not inherit it)."""
    pre = f"sys.path.insert(0, {str(first)!r}); " if first is not None else ""
    code = f"import sys; {pre}from dsa.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=env or env_with())


# --- the registry -------------------------------------------------------------------------


def test_the_built_ins_register_through_entry_points_of_dsa_swarm():
    from dsa.agent.adversaries import ADVERSARIES
    from dsa.agent.behaviours import BEHAVIOURS, DsaRW
    from dsa.protocol.shapes import SHAPES, circle
    from dsa.world.radio import RADIO_MODELS
    from dsa.world.scenario import SCENARIOS
    from dsa.world.tick_metrics import METRICS

    assert BEHAVIOURS.names()[:0] == [] and {"rw", "sf", "ke"} <= set(BEHAVIOURS)
    assert {"convergence", "logistics", "shapes"} <= set(SCENARIOS)
    assert {"circle", "horizontal_bar", "vertical_bar", "wavy", "cross", "square_ring"} <= set(SHAPES)
    assert {"perfect", "model"} <= set(RADIO_MODELS) and {"spoof", "replay", "silent", "noisy"} <= set(ADVERSARIES)
    assert "nearest_neighbour" in METRICS
    info = BEHAVIOURS.info("rw")
    assert (info.kind, info.distribution, info.value) == ("behaviour", "dsa-swarm", "dsa.agent.behaviours:DsaRW")
    assert info.version and BEHAVIOURS.load("rw") is DsaRW and BEHAVIOURS["rw"] is DsaRW
    assert SHAPES.load("circle") is circle
    every = plugins.all_plugins()
    assert [p.kind for p in every] == sorted((p.kind for p in every), key=list(plugins.GROUPS).index)
    for kind in plugins.GROUPS:
        names = [p.name for p in every if p.kind == kind]
        assert names == sorted(names), kind


def test_an_unknown_name_is_one_line_that_lists_the_choices():
    from dsa.agent.behaviours import BEHAVIOURS
    from dsa.world.scenario import get_scenario

    with pytest.raises(SettingsError) as e:
        BEHAVIOURS.load("zigzag")
    assert str(e.value) == f"unknown behaviour 'zigzag': choose from {', '.join(BEHAVIOURS.names())}"
    assert "\n" not in str(e.value) and {"ke", "rw", "sf"} <= set(BEHAVIOURS.names())
    with pytest.raises(SettingsError, match="unknown scenario 'x': choose from convergence, logistics, shapes"):
        get_scenario("x")  # (other installed distributions may add names: the built-ins are sorted among them)
    radios = plugins.registry("radio_model")
    with pytest.raises(SettingsError, match=f"^unknown radio model 'x': choose from {', '.join(radios.names())}$"):
        radios.load("x")


def test_plugins_are_discovered_with_their_distribution_and_imported_only_when_loaded(installed):
    from dsa.agent.behaviours import BEHAVIOURS

    assert "spin" in BEHAVIOURS and "dsa_testplugins" not in sys.modules  # names only: nothing imported
    info = BEHAVIOURS.info("spin")
    assert (info.distribution, info.version, info.label) == ("dsa-testplugins", "0.3.0",
                                                             "behaviour 'spin' (dsa-testplugins 0.3.0)")
    mine = [p for p in plugins.all_plugins() if p.distribution == "dsa-testplugins"]
    assert {(p.kind, p.name) for p in mine} == {(k, n) for k, g in plugins.GROUPS.items()
                                                for n in ENTRY_POINTS[g]}
    assert BEHAVIOURS.load("spin") is BEHAVIOURS.load("spin")  # imported once, cached
    assert "dsa_testplugins" in sys.modules


def test_a_name_registered_twice_is_an_error_that_names_both(installed, tmp_path):
    other = make_distribution(tmp_path / "other", name="dsa-otherplugins", version="1.2",
                              entry_points={"dsa.behaviours": {"spin": "dsa_testplugins:Boom"}})
    sys.path.insert(0, str(other))
    plugins.refresh()
    try:
        from dsa.agent.behaviours import BEHAVIOURS

        assert [i.distribution for i in BEHAVIOURS.infos() if i.name == "spin"] == ["dsa-otherplugins",
                                                                                  "dsa-testplugins"]
        with pytest.raises(SettingsError, match=r"behaviour 'spin' is registered by dsa-otherplugins 1.2 .* and "
                                                r"dsa-testplugins 0.3.0 .*: uninstall one of them"):
            BEHAVIOURS.load("spin")
    finally:
        sys.path.remove(str(other))
        plugins.refresh()


def test_a_plugin_that_does_not_import_or_is_not_of_its_kind_is_a_plugin_error(installed):
    from dsa.agent.behaviours import BEHAVIOURS

    with pytest.raises(PluginError) as e:
        BEHAVIOURS.load("broken")
    assert str(e.value) == ("plugin behaviour 'broken' (dsa-testplugins 0.3.0): failed to import "
                            "dsa_testplugins_missing:Thing: ModuleNotFoundError: No module named 'dsa_testplugins_missing'")
    with pytest.raises(PluginError, match="is not a behaviour"):
        BEHAVIOURS.load("notone")


def test_dsa_plugins_lists_name_kind_distribution_and_version(installed, capsys):
    from dsa.cli import main

    assert main(["plugins", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {(p["kind"], p["name"]): p for p in out["plugins"]}
    assert rows[("behaviour", "rw")]["distribution"] == "dsa-swarm"
    assert rows[("behaviour", "spin")]["distribution"] == "dsa-testplugins"
    assert rows[("metric", "alive_count")]["version"] == "0.3.0"
    assert set(out["groups"]) == set(plugins.GROUPS)
    assert main(["plugins", "--kind", "shape"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split() == ["name", "kind", "distribution", "version"]
    assert any(line.split() == ["disc", "shape", "dsa-testplugins", "0.3.0"] for line in table)
    assert all(line.split()[1] == "shape" for line in table[1:])


# --- every kind chosen by name in `dsa sim` ------------------------------------------------


def _sim(**kw):
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    return run_inprocess(make_settings(**kw))


def test_a_behaviour_plugin_runs_deterministically(installed):
    a, b = _sim(behaviour="spin", robots=4, duration=2), _sim(behaviour="spin", robots=4, duration=2)
    assert a.summary()["behaviour"] == "spin"
    assert all(fw.behaviour.state == "spin" for fw in a.firmware.values())
    ra, rb = a.world.robot_rows(), b.world.robot_rows()
    assert ra["gt_x"].tolist() == rb["gt_x"].tolist()


def test_scenario_shape_radio_adversary_and_metric_plugins(installed, tmp_path):
    from dsa.settings import make_settings

    s = make_settings(scenario="tiny", robots=4, arena=1.5, duration=2, shapes="disc:r=0.5,circle", radio_model="deaf",
                      adversary=["1:mute"], metric=["alive_count", "nearest_neighbour"])
    assert s.world.placement_gap == 0.1 and s.firmware.behaviour == "spin" and s.world.radio.model == "deaf"
    from dsa.runners.inprocess import run_inprocess

    r = run_inprocess(s)
    out = r.summary()
    assert out["packets_sent"] > 0 and out["packets_delivered"] == 0 and out["radio"]["model"] == "deaf"
    assert out["tick_metrics"]["alive_count"]["alive"] == {"final": 4.0, "mean": 4.0}
    assert set(out["tick_metrics"]["nearest_neighbour"]) == {"mean_m", "min_m"}
    ts = r.world.timeseries()
    assert list(ts)[-4:] == ["alive_count.alive", "alive_count.mean_x", "nearest_neighbour.mean_m",
                             "nearest_neighbour.min_m"]
    sf = _sim(behaviour="sf", shapes="disc:r=0.5,circle", robots=4, duration=2, shape_interval=1)
    assert sf.summary()["shapes"] == ["disc", "circle"] and len(sf.world.timeseries()["in_shape_fraction"]) > 0
    with pytest.raises(SettingsError, match="shape 'disc' has no parameter q: use r"):
        make_settings(shapes="disc:q=1")
    with pytest.raises(SettingsError, match=r"^unknown metric 'nope': choose from alive_count, bad_metric, .*nearest"):
        make_settings(metric=["nope"])
    with pytest.raises(SettingsError, match=r"^unknown adversary 'nope': choose from crash, mute, noisy, .*spoof"):
        make_settings(adversary=["1:nope"])


def test_a_metric_plugin_lands_in_timeseries_csv_and_metrics_json(installed, tmp_path):
    out = tmp_path / "run"
    p = dsa("sim", "--robots", "3", "--duration", "2", "--metric", "alive_count", "--json", "--out", str(out),
            "--no-rrd", "--viewer", "none", env=env_with(installed))
    assert p.returncode == 0, p.stderr
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["alive_count.alive", "alive_count.mean_x"]
    assert json.loads((out / "metrics.json").read_text())["tick_metrics"]["alive_count"]["alive"]["final"] == 3.0


def test_without_plugins_the_outputs_have_only_the_built_in_columns():
    from dsa.world.metrics import TIMESERIES_COLUMNS

    r = _sim(robots=3, duration=1)
    assert tuple(r.world.timeseries()) == TIMESERIES_COLUMNS and "tick_metrics" not in r.summary()


# --- bad plugins: named in one line, the run stopped, what it has kept ---------------------


@pytest.mark.parametrize("behaviour,tick,problem", [
    ("boom", 30, "raised ValueError: boom at half a second"),
    ("notfinite", 15, "returned a non-finite velocity (nan, 0.0)"),
    ("toofast", 15, "returned an over-speed (|v| = 2 m/s > v_max 1) velocity (2.0, 0.0)"),
])
def test_a_behaviour_that_raises_or_returns_a_bad_velocity_is_named_with_robot_and_tick(installed, behaviour, tick,
                                                                                       problem):
    with pytest.raises(PluginError) as e:
        _sim(behaviour=behaviour, robots=3, duration=2)
    assert (e.value.robot, e.value.tick) == (0, tick)
    assert str(e.value) == f"plugin behaviour '{behaviour}' (dsa-testplugins 0.3.0), robot 0, tick {tick}: {problem}"


def test_an_adversary_that_raises_and_a_metric_that_raises_are_named(installed):
    with pytest.raises(PluginError, match=r"^plugin adversary 'crash' \(dsa-testplugins 0.3.0\), robot 2, tick \d+: "
                                          "raised RuntimeError: forger crashed$"):
        _sim(robots=3, duration=2, adversary=["2:crash"])
    with pytest.raises(PluginError, match=r"^plugin metric 'bad_metric' \(dsa-testplugins 0.3.0\), tick 12: "
                                          "raised ValueError: metric broke$"):
        _sim(robots=3, duration=2, metric=["bad_metric"])


def test_dsa_sim_stops_on_a_bad_plugin_with_exit_1_and_writes_a_partial_result(installed, tmp_path):
    out = tmp_path / "run"
    p = dsa("sim", "--behaviour", "boom", "--robots", "3", "--duration", "5", "--json", "--out", str(out), "--no-rrd",
            "--viewer", "none", env=env_with(installed))
    assert p.returncode == 1
    line = "plugin behaviour 'boom' (dsa-testplugins 0.3.0), robot 0, tick 30: raised ValueError: boom at half a second"
    assert p.stderr.splitlines()[0] == f"dsa sim: {line}"
    summary = json.loads(p.stdout)
    written = json.loads((out / "metrics.json").read_text())
    for r in (summary, written):
        assert r["partial"] is True and r["plugin_error"] == line and r["final_tick"] == 29
    assert len((out / "robots.csv").read_text().splitlines()) > 1
    p = dsa("sim", "--behaviour", "broken", "--robots", "3", "--duration", "1", env=env_with(installed))
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 2, p.stderr  # the line, then "no result"
    assert "plugin behaviour 'broken' (dsa-testplugins 0.3.0), robot 0: failed to import" in p.stderr


def test_a_step_that_hangs_is_interrupted_and_named(installed):
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    t0 = time.monotonic()
    with pytest.raises(PluginError) as e:
        run_inprocess(make_settings(behaviour="sleepy", robots=3, duration=2), plugin_timeout=0.3)
    assert time.monotonic() - t0 < 10  # not the 30 s it sleeps
    assert str(e.value) == ("plugin behaviour 'sleepy' (dsa-testplugins 0.3.0), robot 0, tick 12: took longer than "
                            "the 0.3 s step budget (--plugin-timeout)")


def test_off_the_main_thread_a_slow_step_is_named_once_it_returns(installed):
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    caught: list[BaseException] = []

    def run() -> None:
        try:
            run_inprocess(make_settings(behaviour="drowsy", robots=2, duration=1), plugin_timeout=0.2)
        except BaseException as exc:  # noqa: BLE001 -- handed to the test's thread
            caught.append(exc)

    t = threading.Thread(target=run)
    t.start()
    t.join(30)
    assert len(caught) == 1 and isinstance(caught[0], PluginError), caught
    assert "robot 0, tick 12: took longer than the 0.2 s step budget" in str(caught[0])


def test_a_fast_run_is_never_late_and_the_budget_can_be_off(installed):
    a = _sim(behaviour="spin", robots=3, duration=1)
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    b = run_inprocess(make_settings(behaviour="spin", robots=3, duration=1), plugin_timeout=0)
    assert a.world.robot_rows()["gt_x"].tolist() == b.world.robot_rows()["gt_x"].tolist()


def test_the_firmware_checks_the_velocity_where_it_enters():
    """A numpy scalar is a float on the wire; v_max plus float rounding is scaled back, as ever."""
    import numpy as np

    from dsa.agent.behaviours import Behaviour
    from dsa.agent.firmware import Firmware
    from dsa.protocol.frames import TickFrame

    fw = Firmware(0, 1)

    class Edge(Behaviour):
        def command(self, s):
            return np.float32(self.p.v_max) * np.float32(1.0000001), np.float64(0.0)

    fw.behaviour = Edge(fw.p, fw.rng)
    cmd = fw.step(TickFrame(0, 0, 0.0, 1 / 60, (0.0, 0.0), (), (), None))
    assert type(cmd.cmd_vel[0]) is float and math.hypot(*cmd.cmd_vel) <= fw.p.v_max


# --- `dsa run`: the run config names the plugins, the agents load and check them ----------


def test_the_run_config_names_the_plugins_with_distribution_and_version(installed):
    from dsa.runners.launch import run_config
    from dsa.settings import make_settings

    cfg = run_config(make_settings(scenario="tiny", robots=4, shapes="disc", adversary=["2:mute"],
                                   metric=["alive_count"]), plugin_timeout=2.5)
    got = {(p["kind"], p["name"]): (p["distribution"], p["version"]) for p in cfg["plugins"]}
    assert got[("behaviour", "spin")] == ("dsa-testplugins", "0.3.0") == got[("scenario", "tiny")]
    assert got[("shape", "disc")] == got[("metric", "alive_count")] == got[("adversary", "mute")]
    assert got[("radio_model", "perfect")][0] == "dsa-swarm"
    assert next(p for p in cfg["plugins"] if p["kind"] == "adversary")["robots"] == [2]
    assert cfg["plugin_timeout"] == 2.5
    from dsa.protocol import framecodec

    assert framecodec.decode_config(framecodec.encode_config(cfg))["plugins"][0]["name"] == "spin"


def test_an_agent_checks_the_run_s_plugins_against_its_own(installed):
    need = [{"kind": "behaviour", "name": "spin", "distribution": "dsa-testplugins", "version": "0.3.0"},
            {"kind": "scenario", "name": "elsewhere", "distribution": "dsa-world-only", "version": "1"},
            {"kind": "adversary", "name": "gone", "distribution": "dsa-gone", "version": "2", "robots": [5]}]
    plugins.check_installed(need, robots=[0, 1])  # the scenario is the world's; the adversary robot 5's
    with pytest.raises(SettingsError, match=r"^this run needs adversary 'gone' from dsa-gone 2, which is not "
                                            r"installed here: pip install 'dsa-gone==2'$"):
        plugins.check_installed(need, robots=[5])
    with pytest.raises(SettingsError, match=r"^this run needs behaviour 'spin' from dsa-testplugins 0.4.0, but "
                                            r"dsa-testplugins 0.3.0 is installed here: pip install 'dsa-testplugins==0.4.0'$"):
        plugins.check_installed([{**need[0], "version": "0.4.0"}])
    with pytest.raises(SettingsError, match=r"but here 'spin' comes from dsa-testplugins 0.3.0"):
        plugins.check_installed([{**need[0], "distribution": "dsa-spin"}])


def test_dsa_run_loads_a_behaviour_plugin_by_name_bit_identical_to_dsa_sim(installed, tmp_path):
    args = ["--behaviour", "spin", "--robots", "3", "--duration", "2", "--seed", "5", "--json"]
    env = env_with(installed)
    run = dsa("run", *args, "--out", str(tmp_path / "run"), env=env)
    sim = dsa("sim", *args, "--out", str(tmp_path / "sim"), "--no-rrd", "--viewer", "none", env=env)
    assert run.returncode == 0 and sim.returncode == 0, run.stderr + sim.stderr
    for name in ("robots.csv", "timeseries.csv"):
        assert (tmp_path / "run" / name).read_text() == (tmp_path / "sim" / name).read_text()


def test_dsa_run_refuses_when_the_agents_lack_the_plugin_or_have_another_version(installed, tmp_path):
    args = ("run", "--behaviour", "spin", "--robots", "2", "--duration", "1")
    p = dsa(*args, first=installed, env=env_with())  # the world sees dsa-testplugins, its agents do not
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith(
        "agent: this run needs behaviour 'spin' from dsa-testplugins 0.3.0, which is not installed here: "
        "pip install 'dsa-testplugins==0.3.0'"), p.stderr
    older = make_distribution(tmp_path / "older", version="0.2.0")
    p = dsa(*args, first=installed, env=env_with(older))
    assert p.returncode == 2 and "but dsa-testplugins 0.2.0 is installed here" in p.stderr, p.stderr


def test_dsa_run_names_a_plugin_that_does_not_import_in_the_agents_with_exit_1(installed):
    p = dsa("run", "--behaviour", "broken", "--robots", "2", "--duration", "1", env=env_with(installed))
    assert p.returncode == 1, p.stderr
    assert re.search(r"^dsa run: plugin behaviour 'broken' \(dsa-testplugins 0.3.0\), robot [01]: failed to import "
                     "dsa_testplugins_missing:Thing: ModuleNotFoundError", p.stderr, re.MULTILINE), p.stderr
    assert "before tick 0: no result" in p.stderr


@pytest.mark.parametrize("behaviour,extra,problem", [
    ("boom", (), "tick 30: raised ValueError: boom at half a second"),
    ("sleepy", ("--plugin-timeout", "0.5"), "tick 12: took longer than the 0.5 s step budget"),
])
def test_dsa_run_stops_on_an_agent_s_bad_plugin_with_exit_1_and_a_partial_result(installed, tmp_path, behaviour,
                                                                                extra, problem):
    out = tmp_path / "run"
    t0 = time.monotonic()
    p = dsa("run", "--behaviour", behaviour, "--robots", "2", "--duration", "30", "--json", "--out", str(out),
            *extra, env=env_with(installed))
    assert p.returncode == 1, p.stderr
    assert time.monotonic() - t0 < 60
    first = p.stderr.strip().splitlines()
    plugin_line = next(line for line in first if line.startswith("dsa run: plugin"))
    assert re.search(rf"plugin behaviour '{behaviour}' \(dsa-testplugins 0.3.0\), robot [01], {problem}", plugin_line), \
        plugin_line  # both robots fail at that tick, each in its own agent process: either may be first
    r = json.loads((out / "metrics.json").read_text())
    assert r["partial"] is True and problem in r["plugin_error"] and r["final_tick"] < 30 * 60


def test_the_example_plugin_of_docs_plugins_md_runs(tmp_path):
    """docs/plugins.md's complete behaviour plugin, as written there: its pyproject.toml's entry
    point and its module, installed as a dist-info folder, run by name."""
    import tomllib

    doc = (ROOT / "docs" / "plugins.md").read_text()
    toml_text = re.search(r"```toml\n(.*?)```", doc, re.DOTALL).group(1)
    module = re.search(r"```python\n(.*?)```", doc, re.DOTALL).group(1)
    project = tomllib.loads(toml_text)["project"]
    eps = project["entry-points"]
    assert eps == {"dsa.behaviours": {"spin": "dsa_spin:Spin"}}
    site = tmp_path / "site"
    make_distribution(site, name=project["name"], version=project["version"], entry_points=eps, source="")
    (site / "dsa_testplugins.py").unlink()
    (site / "dsa_spin.py").write_text(module)
    sys.path.insert(0, str(site))
    plugins.refresh()
    try:
        from dsa.agent.behaviours import BEHAVIOURS

        assert BEHAVIOURS.info("spin").label == "behaviour 'spin' (dsa-spin 0.1.0)"
        r = _sim(behaviour="spin", robots=4, duration=3)
        assert {fw.behaviour.state for fw in r.firmware.values()} <= {"spin", "home"}
    finally:
        sys.path.remove(str(site))
        sys.modules.pop("dsa_spin", None)
        plugins.refresh()


# --- ROS 2: behaviour:=NAME on the firmware node ----------------------------------------


@pytest.mark.e2e
@pytest.mark.timeout(400)
def test_the_ros2_node_picks_a_behaviour_plugin_by_name_and_stops_on_a_bad_one(ros, procs, installed, tmp_path,
                                                                              monkeypatch):
    from tests.zenoh_helpers import wait_for

    monkeypatch.setenv("PYTHONPATH", f"{installed}{os.pathsep}{os.environ['PYTHONPATH']}")
    node = ["-m", "dsa_dots.firmware_node", "--ros-args", "-r", "__ns:=/robot_0", "-p"]
    nope = procs.start([*node, "behaviour:=nope"], tmp_path, "nope")
    broken = procs.start([*node, "behaviour:=broken"], tmp_path, "broken")
    twice = procs.start([*node, "firmware:=behaviour=sf"], tmp_path, "twice")
    assert nope.wait(120) == 2 and "unknown behaviour 'nope': choose from boom, broken" in nope.stderr()
    assert broken.wait(120) == 1, broken.stderr()
    assert "plugin behaviour 'broken' (dsa-testplugins 0.3.0): failed to import" in broken.stderr()
    assert twice.wait(120) == 2 and "give it as behaviour:=NAME" in twice.stderr()
    face = procs.start(["-m", "dsa", "dots", "world", "--robots", "2", "--arena", "2", "--seed", "1", "--duration",
                        "120", "--wait-robots", "240", "--json", "-v"], tmp_path, "face")
    wait_for(lambda: "robots in a" in face.stderr() or face.p.poll() is not None, 120, "the face")
    assert face.p.poll() is None, face.stderr() + face.stdout()
    robot = ["-m", "dsa_dots.robot", "--ros-args", "-p", "robots:=2", "-p", "use_sim_time:=true", "-p",
             "odom_timeout:=120.0", "-r"]
    spin = procs.start([*robot, "__ns:=/robot_0", "-p", "behaviour:=spin"], tmp_path, "spin")
    boom = procs.start([*robot, "__ns:=/robot_1", "-p", "behaviour:=boom"], tmp_path, "boom")
    assert boom.wait(300) == 1, boom.stderr() + face.stderr()
    assert re.search(r"plugin behaviour 'boom' \(dsa-testplugins 0.3.0\), robot 1, tick \d+: raised ValueError: boom at "
                     "half a second", boom.stderr()), boom.stderr() + face.stderr()
    assert spin.p.poll() is None, spin.stderr()  # the other robot runs on
