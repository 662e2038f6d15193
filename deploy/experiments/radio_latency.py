"""Beyond the paper: radio latency (`dsa experiment radio-latency`): t_conv, final r_error,
bandwidth and flops against an extra one-way latency of 0-500 ms. The sweep is
radio_sweep.py's; this module holds the grid."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from dsa.experiments.experiment import Grid
from dsa.experiments.radio_sweep import RADIO_BASE, RadioSweep


class RadioLatency(RadioSweep):
    name = "radio-latency"
    figure = "Beyond the paper: radio latency"
    help = "t_conv, final r_error, bandwidth and flops against an extra one-way latency of 0-500 ms"
    claim = "Not in the paper (its radio delivers on the next tick). How much latency does DSA tolerate?"
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "latency": [0.0, 0.2], "seeds": 1},
        "quick": {**RADIO_BASE, "latency": [0.0, 0.2, 0.5], "seeds": 3},
        "full": {**RADIO_BASE, "latency": [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0], "seeds": 20},
    }
