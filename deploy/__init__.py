"""`dsa`: the DSA swarm emulator, and the package every part of it installs under.

The folders of the checkout install as one namespace (pyproject.toml, package-dir): deploy/ is
this package, the composition root (the command line, the runners, the process shells, the
experiments); agent/ is `dsa.agent` (the firmware), world/ is `dsa.world` (physics, sensing,
radio, metrics, the tick coordinator) and protocol/ is `dsa.protocol` (frames, wire bytes,
keys). Nothing is imported here: a robot's slim install imports `dsa.agent` without the
emulator's dependencies (numpy is all the firmware needs).
"""
