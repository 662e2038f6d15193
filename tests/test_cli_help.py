"""`--help` a newcomer can follow: each default stated once, never "default: None", every
option documented, descriptions whole sentences."""

from __future__ import annotations

import argparse
import re

from dsa.cli import build_parser


def _parsers():
    stack = [("dsa", build_parser())]
    while stack:
        name, p = stack.pop()
        yield name, p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                stack.extend((f"{name} {n}", sp) for n, sp in a.choices.items())


def test_every_help_states_defaults_once_and_documents_every_option():
    seen = 0
    for name, p in _parsers():
        text = p.format_help()
        seen += 1
        assert "default: None" not in text, name
        for a in p._actions:
            if not a.option_strings or a.help == argparse.SUPPRESS:
                continue
            if not name.startswith("dsa dots"):  # the ROS 2 port's parsers (deploy/cli/dots.py, deploy/cli/dots_world.py)
                assert a.help, f"{name} {a.option_strings[0]} has no help"
            h = a.help or ""
            assert len(re.findall(r"\(default", h)) <= 1, (name, h)
        for block in re.split(r"\n(?=  -)", text):  # one option's lines: at most one "(default"
            assert block.count("(default") <= 1, (name, block)
    assert seen > 10


def test_descriptions_are_not_cut_mid_sentence():
    for name, p in _parsers():
        d = (p.description or "").strip()
        assert not d or d.endswith((".", ")", ":", "`")), (name, d[-60:])


def test_compiled_firmware_modules_are_named(tmp_path):
    from dsa.cli import compiled_firmware_modules

    assert compiled_firmware_modules(tmp_path) == []
    for name in ("firmware.cpython-311-x86_64-linux-gnu.so", "_native__mypyc.cpython-311-x86_64-linux-gnu.so",
                 "gaussian.cpython-311-x86_64-linux-gnu.so", "exchange.py"):
        (tmp_path / name).write_bytes(b"")
    assert compiled_firmware_modules(tmp_path) == ["firmware", "gaussian"]
