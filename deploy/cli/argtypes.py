"""argparse ``type=`` wrappers of the shells' and protocol's plain parsers.

The parsers raise ValueError with a one-line message; argparse shows only the message of an
ArgumentTypeError (any other error becomes "invalid <function name> value"), so each wrapper
converts one into the other and the user reads the parser's own words.
"""

from __future__ import annotations

import argparse


def name_value(text: str) -> tuple[str, object]:
    """``--set NAME=VALUE`` (both DOTS sides): protocol/dots_radio.py's parse_setting, its
    ValueError as argparse's error (``argument --set: 'x': use NAME=VALUE``)."""
    from dsa.protocol.dots_radio import parse_setting

    try:
        return parse_setting(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
