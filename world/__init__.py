"""The world: physics, sensors, radio gating, byte accounting, metrics. Imports protocol/ only."""
