"""Outputs are never lost: paths checked before the run, files whole or absent, the result
printed even when a file cannot be written, and an interrupted run writes what it has."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from collections import namedtuple

import numpy as np
import pytest

from dsa.cli import main
from dsa.protocol.errors import SettingsError
from dsa.report import check_output_paths
from dsa.world.rowstream import CsvStream
from tests.zenoh_helpers import ROOT, read_csv, wait_for


def _sim(*args: str) -> list[str]:
    return ["sim", "--duration", "3", "--robots", "4", "--arena", "3", "--no-rrd", "--viewer", "none", *args]


@pytest.mark.parametrize("case", ["file", "under_file", "proc", "rrd_dir"])
def test_bad_output_paths_fail_before_the_run_in_one_line(case, tmp_path, capsys, monkeypatch):
    f = tmp_path / "a_file"
    f.write_text("x")
    args = {"file": ["--out", str(f)], "under_file": ["--out", str(f / "sub")], "proc": ["--out", "/proc/nope"],
            "rrd_dir": ["--rrd", str(tmp_path)]}[case]
    ran = []
    monkeypatch.setattr("dsa.runners.inprocess.World", lambda *a, **k: ran.append(1))
    assert main(["sim", "--duration", "3", "--viewer", "none", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (len(err) == 1 and "choose another" in err[0]) or "give a" in err[0], err
    assert ran == []  # found before the run, not after it
    assert f.read_text() == "x"


def test_a_full_disk_fails_before_the_run(tmp_path, monkeypatch, capsys):
    Vfs = namedtuple("Vfs", "f_bavail f_frsize")
    monkeypatch.setattr(os, "statvfs", lambda p: Vfs(16, 4096))  # 64 KiB free
    with pytest.raises(SettingsError, match=r"only 64\.0 KiB free"):
        check_output_paths(out=str(tmp_path / "o"), n_robots=10, duration_s=180)
    with pytest.raises(SettingsError, match="free"):
        check_output_paths(rrd=tmp_path / "x.rrd", n_robots=10, duration_s=180)
    assert main(_sim("--out", str(tmp_path / "o"))) == 2  # before Rerun or the run is touched
    assert "free" in capsys.readouterr().err


def test_stream_is_whole_or_absent(tmp_path):
    s = CsvStream(tmp_path / "r.csv", ("t", "id"), int_columns=("id",))
    s.write(np.array([[0.5, 1.0], [np.nan, 2.0]]))
    assert not (tmp_path / "r.csv").exists()  # nothing at the target during the run
    assert s.commit() is None
    assert (tmp_path / "r.csv").read_bytes() == b"t,id\r\n0.5,1\r\n,2\r\n"  # as deploy/report.py writes
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_a_write_that_fails_after_the_run_still_prints_the_result(tmp_path, monkeypatch, capsys):
    real = CsvStream.write

    def full(self, rows):
        if self.path.name == "robots.csv" and self.rows > 40:
            self._fail(OSError(errno.ENOSPC, "No space left on device"))
            return
        real(self, rows)

    monkeypatch.setattr(CsvStream, "write", full)
    out = tmp_path / "o"
    assert main(_sim("--out", str(out), "--json")) == 1
    cap = capsys.readouterr()
    res = json.loads(cap.out)  # the result is not lost
    assert res["ticks"] == 180
    assert "could not write" in cap.err and "robots.csv" in cap.err and "No space left" in cap.err
    assert not (out / "robots.csv").exists()  # absent, not cut mid-row
    assert json.loads((out / "metrics.json").read_text())["ticks"] == 180
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "timeseries.csv"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_writes_what_there_is_marked_partial(tmp_path, sig):
    out = tmp_path / "o"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "dsa.cli", *_sim("--out", str(out), "--json"),
                          "--duration", "3000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT, env=env,
                         stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: any(f.name.startswith(".robots.csv.partial") and f.stat().st_size > 20_000
                             for f in out.glob(".*")), 240, "rows to stream")
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + sig, stderr
    res = json.loads(stdout)
    assert res["partial"] is True and res["interrupted"] == signal.Signals(sig).name
    m = json.loads((out / "metrics.json").read_text())
    assert m["partial"] is True and 0 < m["final_tick"] < 180_000
    rows = read_csv(out / "robots.csv")
    assert all(len(r) == 7 for r in rows) and len(rows) > 100  # whole rows only
    assert not [f for f in out.iterdir() if f.name.startswith(".")]
    assert b"Traceback" not in stderr


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs (root only; skipped elsewhere), unmounted afterwards."""
    d = tmp_path / "tiny"
    d.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a small tmpfs")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.mark.parametrize("cmd", [["sim", "--out"], ["sim", "--rrd"], ["run", "--out"]])
def test_a_really_full_disk_stops_at_once_in_one_line(tiny_disk, cmd):
    target = str(tiny_disk / ("x.rrd" if cmd[1] == "--rrd" else "out"))
    # an hour of simulated time: a run that started would outlast the timeout by far
    p = subprocess.run([sys.executable, "-m", "dsa.cli", cmd[0], "--robots", "4", "--duration", "3600",
                        cmd[1], target, "--viewer", "none"], capture_output=True, text=True, cwd=ROOT,
                       timeout=240, stdin=subprocess.DEVNULL)
    assert p.returncode == 2, p.stderr
    assert "free" in p.stderr and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not list(tiny_disk.rglob("*.csv"))


def test_a_signal_inside_a_pymunk_callback_is_not_lost():
    """Rule 3 of deploy/cli/signals.py: an Interrupted raised in pymunk's collision callback
    (where a signal lands if it arrives mid-step) is swallowed by cffi; the hook re-sends it."""
    import pymunk

    from dsa.cli.signals import stop_on_signals
    from dsa.protocol.errors import Interrupted

    space = pymunk.Space()
    for x in (0.0, 0.15):
        body = pymunk.Body(1.0, 1.0)
        body.position = (x, 0.0)
        space.add(body, pymunk.Circle(body, 0.1))

    def begin(arbiter, space, data):
        raise Interrupted(signal.SIGTERM)  # as the signal handler would, mid-step

    space.on_collision(None, None, begin=begin)
    with pytest.raises(Interrupted) as e, stop_on_signals("test"):
        space.step(0.01)  # cffi reports the exception as unraisable and carries on
        deadline = time.monotonic() + 30.0  # generous: the helper thread re-sends it at once
        while time.monotonic() < deadline:
            time.sleep(0.001)
    assert e.value.signum == signal.SIGTERM
