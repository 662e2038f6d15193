"""Every bad input to `dsa` is a one-line error and exit 2, never a traceback.

The property test drives each subcommand's parser with generated values and stops each
command where its real work would start (the runner, the world server, the agent loop):
everything before that -- argparse, settings, output paths, bounds -- runs for real."""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dsa.cli import build_parser
from tests.cli_helpers import run_cli
from tests.zenoh_helpers import ROOT

COMMANDS = (("run",), ("sim",), ("world",), ("agent",), ("bench", "firmware"), ("bench", "convergence"),
            ("dots", "robot"))
PATHS = {"--out", "--rrd", "--export-graph", "--agent-logs", "--cache", "--settings", "--secret-file", "--connect",
         "--log-dir", "--viewer"}
"""Options naming files, directories or viewers: generated values would create them."""
BASE = {("agent",): ["--id", "0"], ("dots", "robot"): ["--robot-id", "0"]}


def _subparser(path: tuple[str, ...]) -> argparse.ArgumentParser:
    p = build_parser()
    for name in path:
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        p = sub.choices[name]
    return p


def _options(path: tuple[str, ...]) -> list[argparse.Action]:
    return [a for a in _subparser(path)._actions
            if a.option_strings and a.option_strings[0] not in PATHS | {"-h"} and a.dest != "help"]


def _run(argv: list[str]) -> tuple[object, str]:
    code, _out, err = run_cli(argv)
    return code, err


VALUES = st.one_of(
    st.integers(-10**13, 10**13).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "-1", "0", "1e12", "-1e-9", "abc", "nan", "inf", "2.5", "70000", "tcp/x", "a=b", "t_message=abc",
                     "n_window=2.5", "eager=yes", "tcp/127.0.0.1:0", "garbage"]),
    st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=10),
)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_parser_value_gives_exit_0_or_2_and_no_traceback(data):
    path = data.draw(st.sampled_from(COMMANDS))
    actions = _options(path)
    argv = [*path, *BASE.get(path, [])]
    for action in data.draw(st.lists(st.sampled_from(actions), min_size=1, max_size=2)):
        argv.append(action.option_strings[0])
        if action.nargs != 0:
            argv.append(data.draw(VALUES))
    out, err = _run(argv)
    assert "Traceback" not in err, (argv, err)
    assert out in (0, 2, "reached"), (argv, out, err)
    if out == 2 and not err.startswith("usage:"):
        assert len(err.strip().splitlines()) == 1, (argv, err)


@pytest.mark.parametrize("argv, says", [
    (["agent", "--id", "-1"], "robot id -1"),
    (["agent", "--id", "70000"], "robot id 70000"),
    (["agent", "--ids", "70000"], "70000"),
    (["run", "--lease-ms", "0"], "--lease-ms"),
    (["run", "--swarm", "0.0"], "--swarm"),  # found by the property test
    (["run", "--zenoh-listen", "garbage"], "not a Zenoh endpoint"),
    (["world", "--zenoh-listen", "tcp/127.0.0.1"], "not a Zenoh endpoint"),
    (["bench", "firmware", "--seconds", "-1"], "--seconds"),
    (["sim", "--duration", "1e12"], "one day"),
    (["run", "--duration", "1e12"], "one day"),
    (["dots", "robot", "--robot-id", "0", "--set", "t_message=abc"], "t_message"),
    (["dots", "robot", "--robot-id", "0", "--set", "n_window=2.5"], "n_window"),
    (["dots", "robot", "--robot-id", "0", "--set", "eager=yes"], "eager"),
])
def test_bad_inputs_seen_with_a_traceback_are_one_line_errors(argv, says):
    out, err = _run(argv)
    assert out == 2, (out, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and says in err, err


def _dsa(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dsa.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, stdin=subprocess.DEVNULL)


def test_world_on_a_busy_port_is_a_one_line_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = _dsa("world", "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--duration", "1", "--join-timeout", "1")
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.strip().splitlines() if not ln.startswith("dsa world: swarm")
             and "not authenticated" not in ln and "ERROR" not in ln and "WARN" not in ln]
    assert "Traceback" not in p.stderr and len(lines) == 1 and str(port) in lines[0], p.stderr
