"""Beyond the paper: send budget (`dsa experiment radio-budget`): t_conv, final r_error,
bandwidth and flops against a per-robot send budget, unlimited down to 50 B/s. The sweep is
radio_sweep.py's; this module holds the grid."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from dsa.experiments.experiment import Grid
from dsa.experiments.radio_sweep import RADIO_BASE, RadioSweep


class RadioBudget(RadioSweep):
    name = "radio-budget"
    figure = "Beyond the paper: send budget"
    help = "t_conv, final r_error, bandwidth and flops against a per-robot send budget, unlimited down to 50 B/s"
    claim = ("Not in the paper (its radio has no cap; it reports a few hundred B/s per robot). How small a "
             "Bluetooth-like budget still converges?")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "budget": [0.0, 100.0], "seeds": 1},
        "quick": {**RADIO_BASE, "budget": [0.0, 300.0, 100.0], "seeds": 3},
        "full": {**RADIO_BASE, "budget": [0.0, 500.0, 300.0, 200.0, 100.0, 50.0, 20.0], "seeds": 20},
    }
