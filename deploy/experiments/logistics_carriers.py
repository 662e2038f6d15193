"""Fig. error (right): s_error against the number of carriers for DSA-RW and DSA-KE, 10 robots
at 0.01 m/s (`dsa experiment logistics-carriers`; the sweep is logistics.py's)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from dsa.experiments import stats
from dsa.experiments.experiment import Grid
from dsa.experiments.logistics import LOG_BASE, Logistics
from dsa.protocol import paper

KE_GAIN_TEST = paper.CLAIM_KE_GAIN / 2
"""'38 % better' (paper), tested as: DSA-KE's gain is more than half of it."""


class LogisticsCarriers(Logistics):
    name = "logistics-carriers"
    figure = "Fig. error (right)"
    help = "s_error against the number of carriers for DSA-RW and DSA-KE (10 robots, 0.01 m/s)"
    claim = ("DSA-RW roughly constant over the number of carriers, DSA-KE much lower, especially with few "
             "carriers; 38 % better at 10 carriers and 0.01 m/s.")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {**LOG_BASE, "robots": 4, "arena": 3.0, "carriers": [1, 2], "v_agg": 0.01, "duration": 5.0,
                  "seeds": 1},
        "quick": {**LOG_BASE, "carriers": [2, 5, 10], "v_agg": 0.01, "duration": 400.0, "seeds": 3},
        "full": {**LOG_BASE, "carriers": [1, 2, 5, 8, 10], "v_agg": 0.01, "duration": 400.0, "seeds": 50},
    }
    xkey = "carriers"
    xlabel = "number of carriers"
    unit = " carriers"

    def fixed_label(self, grid: Grid) -> str:
        return f"$v_{{c\\_agg}}$ = {grid['v_agg']:g} m/s"

    def claim_tests(self, g: dict[str, dict[Any, list]], xs: list[float], grid: Grid) -> list[tuple[bool | None, str]]:
        """At 10 carriers and 0.01 m/s DSA-KE's gain over DSA-RW against the paper's 38 %."""
        if not (10.0 in xs and abs(float(grid["v_agg"]) - 0.01) < 1e-9):
            return []
        rw_x, ke_x = g["rw"].get(10.0, []), g["ke"].get(10.0, [])
        gain = stats.relative_reduction_ci(rw_x, ke_x, centre="mean")
        claim = paper.CLAIM_KE_GAIN
        inside = "inside" if gain.contains(claim) else "outside"
        return [(gain.above(KE_GAIN_TEST) if gain.known else None,
                 f"at 10 carriers and 0.01 m/s ke is {gain.format('{:.0f}', 100, ' %')} better "
                 f"({stats.mann_whitney(ke_x, rw_x, 'less').format()}; paper: {100 * claim:.0f} %, "
                 f"{inside} the interval; test: more than {100 * KE_GAIN_TEST:.0f} %)")]
