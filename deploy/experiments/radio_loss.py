"""Beyond the paper: radio loss (`dsa experiment radio-loss`): t_conv, final r_error, bandwidth
and flops against independent packet loss, and against the burst length of Gilbert-Elliott
loss with links bad 20 % of the time, each burst length beside independent loss at the
per-packet loss it realises (radio_sweep.burst_packet_loss). The sweep is radio_sweep.py's;
this module holds the grid."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from dsa.experiments.experiment import Grid
from dsa.experiments.radio_sweep import RADIO_BASE, RadioSweep


class RadioLoss(RadioSweep):
    name = "radio-loss"
    figure = "Beyond the paper: radio loss"
    help = "t_conv, final r_error, bandwidth and flops against packet loss 0-50 % and the burst length of bursty loss"
    claim = ("Not in the paper (its radio is perfect). Where does DSA stop converging as packets are lost, "
             "independently or in bursts?")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "loss": [0.0, 0.3], "burst_s": [0.5], "burst_rate": 0.2,
                  "burst_matched": 0, "seeds": 1},
        "quick": {**RADIO_BASE, "loss": [0.0, 0.2, 0.4], "burst_s": [0.5, 5.0], "burst_rate": 0.2, "burst_matched": 1,
                  "seeds": 3},
        "full": {**RADIO_BASE, "loss": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98],
                 "burst_s": [0.1, 0.5, 2.0, 5.0],
                 "burst_rate": 0.2, "burst_matched": 1, "seeds": 20},
    }
    """burst_matched 1: each burst length beside independent loss at the loss it realises (radio_sweep.py);
    smoke's one seed of 4 s has nothing to compare, `--set burst_matched=1` turns it on there."""
