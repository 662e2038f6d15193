"""Errors every package can raise and every shell can report in one line."""

from __future__ import annotations


class SettingsError(ValueError):
    """Impossible or unknown settings, found before a run starts.

    The message is one line that says what to change, e.g. "10 robots do not fit a 0.5 m
    arena: use --arena 1.4 or more". The CLI prints it and exits non-zero.
    """
