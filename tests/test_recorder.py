"""deploy/shells/recorder.py and deploy/runners/viewer.py: recordings that Rerun's own reader loads.

Short runs (a few simulated seconds, a few robots); no display, no network beyond 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import socket
import urllib.request
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from dsa.cli import main as dsa  # noqa: E402
from dsa.cli.viewer_flags import add_viewer_arguments  # noqa: E402
from dsa.protocol.errors import SettingsError  # noqa: E402
from dsa.runners.inprocess import run_inprocess  # noqa: E402
from dsa.runners.viewer import open_recorder  # noqa: E402
from dsa.settings import make_settings  # noqa: E402
from dsa.shells.recorder import APPLICATION_ID, STATES, Recorder, new_recording  # noqa: E402

ROBOTS = 4
DURATION = 3.0
EVERY = 6  # 60 Hz physics, 10 Hz logging
N_FRAMES = math.ceil(DURATION * 60 / EVERY)


def read_rrd(path: Path) -> tuple[dict[str, list[tuple[int, dict]]], set[str], list]:
    """entity -> [(tick, {component: value})] sorted by tick; static entities; stores."""
    reader = RrdReader(path)
    rows: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    static: set[str] = set()
    for ch in reader.stream().to_chunks():
        if ch.is_static:
            static.add(ch.entity_path)
            continue
        rb = ch.to_record_batch()
        names = rb.schema.names
        ticks = rb.column(names.index("tick")).to_pylist()
        comps = {n: rb.column(i).to_pylist() for i, n in enumerate(names) if ":" in n}
        for r, t in enumerate(ticks):
            rows[ch.entity_path].append((t, {n: v[r] for n, v in comps.items()}))
    for v in rows.values():
        v.sort(key=lambda x: x[0])
    return dict(rows), static, reader.recordings()


def column(rows: list[tuple[int, dict]], comp: str) -> list:
    return [c[comp] for _, c in rows if comp in c]


@pytest.fixture(scope="module")
def sim_rrd(tmp_path_factory) -> Path:
    """`dsa sim` with --rrd, as a user would run it."""
    out = tmp_path_factory.mktemp("rec")
    path = out / "run.rrd"
    rc = dsa(["sim", "--robots", str(ROBOTS), "--duration", str(DURATION), "--seed", "3", "--viewer", "none",
              "--rrd", str(path), "--json", "--no-progress"])
    assert rc == 0
    return path


def test_recording_loads_with_expected_entities(sim_rrd: Path) -> None:
    rows, static, stores = read_rrd(sim_rrd)
    assert [s.application_id for s in stores] == [APPLICATION_ID]
    for path in ("/world", "/world/arena/walls", "/world/robots"):
        assert path in static
    for path in ("/world/robots/truth", "/world/robots/estimate", "/world/robots/error", "/world/frame/origin",
                 "/world/links", "/world/observations", "/plots/r_error", "/plots/converged_fraction",
                 "/plots/bandwidth", "/plots/bandwidth_per_robot", "/plots/computation",
                 "/plots/computation_per_robot", "/plots/factors", "/plots/observations"):
        assert path in rows, path
    assert "/world/carriers/truth" not in rows and "/plots/s_error" not in rows  # no carriers here


def test_one_position_per_robot_per_frame(sim_rrd: Path) -> None:
    rows, _, _ = read_rrd(sim_rrd)
    truth = rows["/world/robots/truth"]
    assert [t for t, _ in truth] == list(range(0, N_FRAMES * EVERY, EVERY))
    for _, comps in truth:
        assert len(comps["Points2D:positions"]) == ROBOTS
        assert len(comps["Points2D:class_ids"]) == ROBOTS
    half = 0.5 * 5.0
    pos = np.array(column(truth, "Points2D:positions"))
    assert np.all(np.abs(pos) <= half)
    est = rows["/world/robots/estimate"]
    assert all(len(c["Points2D:positions"]) == ROBOTS for _, c in est)


def test_time_series_present(sim_rrd: Path) -> None:
    rows, _, _ = read_rrd(sim_rrd)
    width = {"/plots/r_error": 2, "/plots/converged_fraction": 1, "/plots/bandwidth": 4,
             "/plots/bandwidth_per_robot": ROBOTS, "/plots/computation": 2,
             "/plots/computation_per_robot": ROBOTS, "/plots/factors": 2}
    for path, k in width.items():
        vals = column(rows[path], "Scalars:scalars")
        assert len(vals) == N_FRAMES, path
        assert all(len(v) == k for v in vals), path
    bw = np.array(column(rows["/plots/bandwidth"], "Scalars:scalars"))
    assert bw[-1, 0] > 0 and bw[-1, 1] > 0  # gbp requests and responses flowed
    obs = column(rows["/plots/observations"], "Scalars:scalars")
    assert len(obs) == int(DURATION / 0.5)  # one sample per timestep boundary


def test_values_agree_with_world_metrics(tmp_path: Path) -> None:
    """The recorder's r_error, estimates and s_error are the world's metrics, by construction."""
    s = make_settings("logistics", seed=2, duration=DURATION, robots=ROBOTS, carriers=3)
    rec = new_recording()
    path = tmp_path / "m.rrd"
    rec.set_sinks(rr.FileSink(str(path)))
    recorder = Recorder(rec, s.world, t_node=s.firmware.t_node)
    res = run_inprocess(s, on_tick=recorder.log_tick)
    recorder.close()
    rows, _, _ = read_rrd(path)
    ticks = [t for t, _ in rows["/plots/r_error"]]
    r_rec = np.array([v[0] for v in column(rows["/plots/r_error"], "Scalars:scalars")])
    r_world = res.world.r_error_series()[ticks]
    np.testing.assert_allclose(r_rec, r_world, rtol=1e-9, atol=1e-12)
    # estimate -> truth lines: their mean length is r_error (est_i = p_robot_i + mean origin)
    for (_t, c), r in zip(rows["/world/robots/error"], r_rec):
        seg = np.array(c["LineStrips2D:strips"])
        assert seg.shape == (ROBOTS, 2, 2)
        assert np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1).mean() == pytest.approx(r, rel=1e-6, abs=1e-9)
    ts = res.world.timeseries()
    n = len(ticks)  # the world's timeseries also has the run's last tick (its final figures)
    assert ts["t"][n:].tolist() == pytest.approx([res.world.tick / 60 - 1 / 60]) or len(ts["t"]) == n
    ts = {k: v[:n] for k, v in ts.items()}
    assert ts["t"].tolist() == pytest.approx([t / 60 for t in ticks])
    conv = np.array(column(rows["/plots/converged_fraction"], "Scalars:scalars"))[:, 0]
    np.testing.assert_allclose(conv, ts["converged_fraction"])
    s_rec = np.array(column(rows["/plots/s_error"], "Scalars:scalars"))
    np.testing.assert_allclose(s_rec[:, 0], ts["s_error"], equal_nan=True, rtol=1e-6)
    np.testing.assert_allclose(s_rec[:, 1], ts["s_coverage"], rtol=1e-9)
    boxes = rows["/world/carriers/truth"]
    assert len(boxes) == len(ticks) and all(len(c["Boxes2D:centers"]) == 3 for _, c in boxes)
    # bytes counted on arrival: equal to the world's per-type figures up to one tick of traffic
    bw = np.array(column(rows["/plots/bandwidth"], "Scalars:scalars"))
    assert bw[-1, 1] == pytest.approx(ts["bandwidth_gbp_response"][-1], rel=0.1)


def _viewer_args(tmp_path: Path, *argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_viewer_arguments(p)
    p.add_argument("--out", default=None)
    return p.parse_args(list(argv))


def test_no_sink_no_recorder(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    s = make_settings(duration=1.0, robots=2)
    assert open_recorder(_viewer_args(tmp_path), s) is None
    assert open_recorder(_viewer_args(tmp_path, "--out", str(tmp_path / "o"), "--no-rrd"), s) is None


def test_native_without_display_falls_back(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    s = make_settings(duration=1.0, robots=2)
    assert open_recorder(_viewer_args(tmp_path, "--viewer", "native"), s) is None
    assert "needs a display" in capsys.readouterr().err


def test_out_dir_gets_recording(tmp_path: Path) -> None:
    out = tmp_path / "run"
    rc = dsa(["sim", "--robots", "2", "--duration", "1", "--viewer", "none", "--out", str(out), "--json",
              "--no-progress"])
    assert rc == 0
    assert (out / "recording.rrd").stat().st_size > 0
    assert json.loads((out / "metrics.json").read_text())["robots"] == 2


def _listening_on(port: int) -> set[str]:
    """Local addresses with a TCP socket in LISTEN state on port (Linux /proc/net/tcp, tcp6)."""
    found = set()
    for table, family in (("/proc/net/tcp", socket.AF_INET), ("/proc/net/tcp6", socket.AF_INET6)):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:
                raw = bytes.fromhex(addr)
                # /proc prints each 32-bit word in host byte order
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
                found.add(socket.inet_ntop(family, raw))
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads listening sockets from Linux /proc/net/tcp")
def test_web_viewer_binds_loopback_by_default_and_stops(tmp_path: Path, capsys) -> None:
    s = make_settings(duration=1.0, robots=3)
    args = _viewer_args(tmp_path, "--viewer", "web", "--linger", "0", "--web-port", "0", "--grpc-port", "0",
                        "--rrd", str(tmp_path / "w.rrd"))
    recorder = open_recorder(args, s)
    assert recorder is not None
    err = capsys.readouterr().err
    url = next(line.split("web viewer:", 1)[1].strip() for line in err.splitlines() if "web viewer:" in line)
    m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp://127\.0\.0\.1:(\d+)/proxy", url)
    assert m, url
    web_port, grpc_port = int(m[1]), int(m[2])
    try:
        # the page and the data server listen on loopback only, nowhere else
        assert _listening_on(web_port) == {"127.0.0.1"}
        assert _listening_on(grpc_port) == {"127.0.0.1"}
        run_inprocess(s, on_tick=recorder.log_tick)
        page = urllib.request.urlopen(url, timeout=10).read()
        assert b"<html" in page.lower()
    finally:
        recorder.close()
    assert _listening_on(web_port) == set() and _listening_on(grpc_port) == set()  # the servers are stopped
    rows, _, _ = read_rrd(tmp_path / "w.rrd")
    assert len(rows["/world/robots/truth"]) == 10


ANY_ADDRESS = "0.0.0.0"  # noqa: S104 -- never bound here: only command lines and URLs are built from it


def test_web_host_opens_both_servers_and_names_this_machine(monkeypatch) -> None:
    from dsa.runners.viewer import DEFAULT_WEB_HOST, WebViewer, web_host, web_viewer_command

    args = _viewer_args(Path("."), "--viewer", "web")
    assert args.web_host == DEFAULT_WEB_HOST == "127.0.0.1"
    assert _viewer_args(Path("."), "--web-host", ANY_ADDRESS).web_host == ANY_ADDRESS
    cmd = web_viewer_command("rerun", ANY_ADDRESS, 9090, 9876)
    assert cmd[cmd.index("--bind") + 1] == ANY_ADDRESS and "--serve-web" in cmd
    assert cmd[cmd.index("--web-viewer-port") + 1] == "9090" and cmd[cmd.index("--port") + 1] == "9876"
    assert cmd[cmd.index("--cors-allow-origin") + 1] == "http://*:9090"  # a remote browser may read the data
    assert "--cors-allow-origin" not in web_viewer_command("rerun", "127.0.0.1", 9090, 9876)
    monkeypatch.setattr(socket, "gethostname", lambda: "lab-pc")
    v = WebViewer(process=None, host=ANY_ADDRESS, web_port=9090, grpc_port=9876)  # type: ignore[arg-type]
    assert v.url == "http://lab-pc:9090/?url=rerun%2Bhttp://lab-pc:9876/proxy"
    assert v.sink_url == "rerun+http://127.0.0.1:9876/proxy"  # this process logs over loopback
    v = WebViewer(process=None, host="192.168.1.10", web_port=9090, grpc_port=9876)  # type: ignore[arg-type]
    assert v.url == "http://192.168.1.10:9090/?url=rerun%2Bhttp://192.168.1.10:9876/proxy"
    with pytest.raises(SettingsError, match="--web-host must be an IP address"):
        web_host("localhost")


def test_dead_robot_stays_drawn_as_dead(tmp_path: Path) -> None:
    s = make_settings(duration=2.0, robots=ROBOTS, seed=1)
    rec = new_recording()
    rec.set_sinks(rr.FileSink(str(tmp_path / "d.rrd")))
    recorder = Recorder(rec, s.world, t_node=s.firmware.t_node)

    def on_tick(world, commands):
        if world.tick == 60:
            world.mark_dead(1)
        recorder.log_tick(world, {k: v for k, v in commands.items() if world.tick < 60 or k != 1})

    run_inprocess(s, on_tick=on_tick)
    recorder.close()
    rows, _, _ = read_rrd(tmp_path / "d.rrd")
    dead = STATES.index(next(st for st in STATES if st[0] == "dead"))
    for t, c in rows["/world/robots/truth"]:
        assert len(c["Points2D:positions"]) == ROBOTS
        assert (c["Points2D:class_ids"][1] == dead) == (t >= 60)
    for t, c in rows["/world/robots/estimate"]:
        assert len(c["Points2D:positions"]) == (ROBOTS if t < 60 else ROBOTS - 1)


def test_per_robot_plots_decimated_for_large_swarms(tmp_path: Path) -> None:
    """Above PER_ROBOT_SCALARS_PER_FRAME robots the per-robot plots get every k-th frame only;
    the arena and the swarm-level plots keep every frame (here k forced to 3 on 4 robots)."""
    from dsa.shells.recorder import PER_ROBOT_SCALARS_PER_FRAME

    s = make_settings(seed=4, duration=DURATION, robots=ROBOTS)
    big = make_settings(seed=4, duration=DURATION, robots=10 * PER_ROBOT_SCALARS_PER_FRAME + 1,
                        arena=60.0).world
    assert Recorder(new_recording(), big).per_robot_every == 11
    rec = new_recording()
    path = tmp_path / "d.rrd"
    rec.set_sinks(rr.FileSink(str(path)))
    recorder = Recorder(rec, s.world, t_node=s.firmware.t_node)
    assert recorder.per_robot_every == 1
    recorder.per_robot_every = 3
    run_inprocess(s, on_tick=recorder.log_tick)
    recorder.close()
    rows, _, _ = read_rrd(path)
    full = list(range(0, N_FRAMES * EVERY, EVERY))
    assert [t for t, _ in rows["/world/robots/truth"]] == full
    assert [t for t, _ in rows["/plots/bandwidth"]] == full
    for name in ("/plots/bandwidth_per_robot", "/plots/computation_per_robot"):
        assert [t for t, _ in rows[name]] == full[::3], name
        assert all(len(v) == ROBOTS for v in column(rows[name], "Scalars:scalars"))


def test_radio_adversary_and_suspicion_are_shown(tmp_path: Path) -> None:
    """A lossy radio, a spoofing robot and the defence: lost links, drops by cause that agree
    with the world's counters, per-link loss, the adversary's ring and its suspicion score."""
    s = make_settings(duration=40.0, robots=ROBOTS, arena=2.5, seed=3, radio_loss=0.3, radio_budget=150.0,
                      adversary=["2:spoof"], defence="robust")
    rec = new_recording()
    path = tmp_path / "radio.rrd"
    rec.set_sinks(rr.FileSink(str(path)))
    recorder = Recorder(rec, s.world, t_node=s.firmware.t_node)
    res = run_inprocess(s, on_tick=recorder.log_tick)
    recorder.close()
    rows, static, _ = read_rrd(path)
    assert "/world/robots/adversaries" in static
    ring = rows["/world/robots/adversaries"]
    assert all(len(c["Points2D:positions"]) == 1 for _, c in ring)
    assert len(ring) == len(rows["/world/robots/truth"])
    lost = [c["LineStrips2D:strips"] for _, c in rows["/world/links/lost"]]
    assert sum(len(x) for x in lost) > 0  # at 30 % loss some link loses a packet between frames
    drops = np.array(column(rows["/plots/radio"], "Scalars:scalars"))
    r = res.world.results()
    sent = r["packets_sent"]
    by_cause = r["radio"]["dropped_packets_by_cause"]
    # the last frame is at most one frame (6 ticks) of traffic before the end
    assert drops[-1][3] == pytest.approx(by_cause["loss"] / sent, abs=0.03)
    assert drops[-1][2] == pytest.approx(by_cause["budget"] / sent, abs=0.03)
    assert drops[-1][3] > 0 and drops[-1][2] > 0
    ll = np.array(column(rows["/plots/link_loss"], "Scalars:scalars"))
    assert 0.15 < ll[-1][0] < 0.45 and ll[-1][1] >= ll[-1][0]
    susp = np.array(column(rows["/plots/suspicion"], "Scalars:scalars"))
    assert susp.shape[1] == ROBOTS + 1 and (susp[:, -1] == 1.0).all()
    assert susp[-1][2] >= 1.0  # the spoofer is named by someone
    named = r["suspicion"]["named_final"]
    assert any(2 in v for v in named.values())


def test_shape_outline_traces_the_shapes_boundary() -> None:
    from dsa.protocol import shapes
    from dsa.shells.recorder_draw import SHAPE_GRID_M, shape_outline

    segs = shape_outline(shapes.shape_function("horizontal_bar", {}), 3.75)
    mid = segs.mean(axis=1)
    # every edge lies on the bar's boundary |y| = 0.6 (|x| <= 3) or |x| = 3 (|y| <= 0.6), to a cell
    on_long = (np.abs(np.abs(mid[:, 1]) - 0.6) <= SHAPE_GRID_M) & (np.abs(mid[:, 0]) <= 3.0 + SHAPE_GRID_M)
    on_short = (np.abs(np.abs(mid[:, 0]) - 3.0) <= SHAPE_GRID_M) & (np.abs(mid[:, 1]) <= 0.6 + SHAPE_GRID_M)
    assert (on_long | on_short).all()
    length = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1).sum()
    assert length == pytest.approx(2 * (6.0 + 1.2), rel=0.03)  # the perimeter: a staircase of axis edges


def test_shape_outline_follows_the_schedule_in_the_swarm_frame(tmp_path: Path) -> None:
    s = make_settings(scenario="shapes", duration=4.0, robots=8, arena=3.0, seed=2, shapes="circle,horizontal_bar",
                      shape_interval=2.0)
    rec = new_recording()
    rec.set_sinks(rr.FileSink(str(tmp_path / "s.rrd")))
    recorder = Recorder(rec, s.world, t_node=s.firmware.t_node)
    run_inprocess(s, on_tick=lambda w, c: recorder.log_tick(w, c))
    recorder.close()
    rows, static, _ = read_rrd(tmp_path / "s.rrd")
    drawn = rows["/world/shape"]
    assert "/world/shape" in static and drawn
    from dsa.protocol import shapes
    from dsa.shells.recorder_draw import shape_outline

    circle, bar = (len(shape_outline(shapes.shape_function(n, {}), 3.0)) for n in ("circle", "horizontal_bar"))
    # a new outline when the shape changes at 2 s (tick 120), and the bar's after it
    sizes = {t < 120: len(c["LineStrips2D:strips"]) for t, c in drawn}
    assert sizes == {True: circle, False: bar}
