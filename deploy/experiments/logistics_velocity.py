"""Fig. error (left): s_error against the aggregate carrier velocity for DSA-RW and DSA-KE,
10 robots (`dsa experiment logistics-velocity`; the sweep is logistics.py's)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from dsa.experiments import stats
from dsa.experiments.experiment import Grid
from dsa.experiments.logistics import LOG_BASE, Logistics
from dsa.experiments.rows import mean_sd
from dsa.protocol import paper

S_ERROR_STATIC_TEST_M = 2 * paper.CLAIM_S_ERROR_STATIC
"""'About 0.04 m' with static carriers (paper), tested as: the mean s_error is under twice that."""


class LogisticsVelocity(Logistics):
    name = "logistics-velocity"
    figure = "Fig. error (left)"
    help = "s_error against the aggregate carrier velocity for DSA-RW and DSA-KE (10 robots)"
    claim = "s_error about 0.04 m with static carriers, rising with carrier velocity; DSA-KE below DSA-RW everywhere."
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {**LOG_BASE, "robots": 4, "arena": 3.0, "carriers": 2, "v_agg": [0.0, 0.05], "duration": 5.0,
                  "seeds": 1},
        "quick": {**LOG_BASE, "carriers": 5, "v_agg": [0.0, 0.01, 0.05], "duration": 400.0, "seeds": 3},
        "full": {**LOG_BASE, "carriers": 5, "v_agg": [0.0, 0.005, 0.01, 0.02, 0.03, 0.05], "duration": 400.0,
                 "seeds": 50},
    }
    xkey = "v_agg"
    xlabel = "mean carrier velocity $v_{c\\_agg}$ [m/s]"
    unit = " m/s"

    def fixed_label(self, grid: Grid) -> str:
        return f"{grid['carriers']} carriers"

    def claim_tests(self, g: dict[str, dict[Any, list]], xs: list[float], grid: Grid) -> list[tuple[bool | None, str]]:
        """With static carriers the better behaviour's s_error is about the paper's 0.04 m."""
        if 0.0 not in xs:
            return []
        best = min(("rw", "ke"), key=lambda b: mean_sd(g[b].get(0.0, []))[0])
        s0 = stats.mean_ci(g[best].get(0.0, []))
        return [(s0.below(S_ERROR_STATIC_TEST_M),
                 f"static carriers: s_error {s0.format('{:.3f}', unit=' m')} ({best}; paper: about "
                 f"{paper.CLAIM_S_ERROR_STATIC:g} m; test: under {S_ERROR_STATIC_TEST_M:g} m)")]
