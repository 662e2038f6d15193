"""Rendezvous: a DSA application that is not in the paper, written on the public plugin API only.

Before the shared reference frame has formed a robot random-walks (DSA-RW); once its
estimator reports `converged`, it drives to TARGET, a point of the shared frame. Every robot
means the same place by TARGET only because the frame is shared: that is the point of DSA.
The metric `rendezvous_spread` measures, from ground truth, how tightly the swarm gathers.
"""

TARGET = (0.0, 0.0)
"""The meeting point [m; swarm frame]: the shared frame's origin, the one point every robot
knows without being told."""

__all__ = ["TARGET"]
