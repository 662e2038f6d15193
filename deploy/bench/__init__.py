"""`dsa bench ...`: benchmarks that print their figures (speed targets live here, not in tests).

Their flags live with the command line (deploy/cli/bench_flags.py); each bench's ``run(args)``
reads them by their dests.
"""

from typing import Any, Protocol


class Flags(Protocol):
    """A bench's parsed flags: attributes named by the flags' dests (deploy/cli/bench_flags.py)."""

    def __getattr__(self, name: str, /) -> Any: ...
