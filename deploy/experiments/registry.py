"""Every experiment by its `dsa experiment NAME` name, in the order `--list` and `all` take them:
the paper's figures, then the ones beyond the paper (beyond_paper.py)."""

from __future__ import annotations

from dsa.experiments.adversaries import Adversaries
from dsa.experiments.beta import Beta
from dsa.experiments.conv_vs_tmessage import ConvVsTmessage
from dsa.experiments.density import Density
from dsa.experiments.experiment import Experiment
from dsa.experiments.logistics_carriers import LogisticsCarriers
from dsa.experiments.logistics_velocity import LogisticsVelocity
from dsa.experiments.radio_budget import RadioBudget
from dsa.experiments.radio_latency import RadioLatency
from dsa.experiments.radio_loss import RadioLoss
from dsa.experiments.shapes import Shapes
from dsa.protocol.errors import SettingsError

EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    ConvVsTmessage(), Density(), Beta(), Shapes(), LogisticsVelocity(), LogisticsCarriers(),
    RadioLoss(), RadioLatency(), RadioBudget(), Adversaries(),
)}


def get_experiment(name: str) -> Experiment:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise SettingsError(f"unknown experiment '{name}': choose from {', '.join(EXPERIMENTS)}") from None
