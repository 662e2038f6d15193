"""Puts the pieces together: CLI, launcher, in-process runner, experiments."""
