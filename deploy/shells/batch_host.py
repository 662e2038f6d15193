"""The robots of one agent process in one message each way per tick (`dsa agent --batch`).

The world sends all their frames in one message (``htick/<first>``) and gets all their
commands back in one (``hcmd/<first>``): as columns for a host of many robots
(protocol/columncodec.py: a FrameBatch in, a CommandBatch out), as framecodec's lists of
frames and Commands for a small one (the world decides: deploy/shells/host_columns.py); the
host answers in the form it was sent. Each robot keeps its own session, Firmware and
liveliness token (deploy/shells/agent_process.py); the host rides on the first robot's
session. Needs a contiguous id range.

Rules:
1. Where the batched step applies (agent/swarm.py `Swarm.supports`: a built-in behaviour and
   built-in adversaries, with the defence or without; and `BATCHED_FROM` robots or more, as
   in-process), the host steps
   its robots in one `Swarm.step_batch`, the call the in-process runner makes for a whole
   swarm (arrays in and out); the robots' Firmware objects are the Swarm's. Elsewhere it
   steps each robot's Firmware in turn (the reference). Both give the same bits
   (tests/test_zenoh_run.py: a batched `dsa run` equals `dsa sim`).
2. Validation is each robot's, as without the host: a frame for a robot it does not hold, an
   old tick, or one for a robot that has failed is counted as garbage and dropped. A batch
   that does not verify or decode is garbage as a whole.
3. A batch the world sends again (same tick: our commands were lost) is answered with the
   commands already sent, never stepped twice.
4. The batched step runs built-in code only (rule 1), so it has no plugin to watch; a
   firmware error in it stops every robot of the host, with the tick it happened at.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.swarm import BATCHED_FROM, Swarm
from dsa.protocol import columncodec, framecodec, keys
from dsa.protocol.batches import CommandBatch, FrameBatch
from dsa.protocol.frames import Command, TickFrame
from dsa.protocol.wire import ProtocolError
from dsa.shells import session as zs


class HostedRobot(Protocol):
    """What the host needs of a robot: deploy/shells/agent_process.AgentNode, opened."""

    id: int
    seed: int
    params: FirmwareParams | None
    adversary: str | None
    firmware: Firmware | None
    seal: Any
    sender: bytes
    stats: Any
    last_tick: int
    error: BaseException | None

    def unwatch(self) -> None: ...

    def step(self, frame: TickFrame) -> Command | None: ...

    def _fail(self, frame: TickFrame, exc: BaseException) -> None: ...


class BatchHost:
    """Rules 1-4 for the opened robots ``nodes`` (contiguous ids)."""

    def __init__(self, nodes: Sequence[HostedRobot]) -> None:
        ids = [n.id for n in nodes]
        if ids != list(range(ids[0], ids[0] + len(ids))):
            raise ValueError(f"--batch needs a contiguous id range (a-b), not {ids}")
        self.nodes = {n.id: n for n in nodes}
        self.first, self.last = ids[0], ids[-1]
        self.garbage = 0
        self.swarm: Swarm | None = None
        self.batches = 0
        self.cpu_step_s = 0.0
        self.cpu_batch_s = 0.0
        """Batches stepped, and the receive thread's CPU seconds in their steps and in the whole
        of their handling (unseal, decode, step, encode, seal, publish): the agent prints them
        at exit (one stderr line), to say where its time goes."""
        self._lock = threading.Lock()
        self._last_tick = -1
        self._last_out: bytes | None = None
        self._pub: zs.Publisher | None = None
        self._keep: list = []

    def declare(self, session: zs.Session, swarm: str) -> None:
        """Once every robot has opened (its run config read, its Firmware built) and before
        any joins: the batched step if it applies (rule 1), then the host's keys."""
        self.swarm = self._make_swarm()
        first = self.nodes[self.first]
        self._seal = first.seal
        self._sender = first.sender
        self._tick_key = keys.host_tick(swarm, self.first)
        self._cmd_key = keys.host_cmd(swarm, self.first)
        self._pub = session.declare_publisher(self._cmd_key, express=True,
                                              congestion_control=zs.CongestionControl.BLOCK)
        self._keep.append(self._pub)
        self._keep.append(session.declare_subscriber(self._tick_key, zs.direct_callback(self._on_batch)))
        self._keep.append(session.liveliness().declare_token(keys.host_alive(swarm, self.first, self.last)))

    def _make_swarm(self) -> Swarm | None:
        """A Swarm over the host's robots if they share one seed and settings and it supports
        them; its Firmware objects replace the robots' own (built the same way, none stepped)."""
        nodes = list(self.nodes.values())
        p, seed = nodes[0].params, nodes[0].seed
        if p is None or any(n.params != p or n.seed != seed for n in nodes):
            return None
        adversary = {n.id: n.adversary for n in nodes if n.adversary is not None}
        if len(nodes) < BATCHED_FROM or not Swarm.supports(p, adversary):
            return None
        sw = Swarm(list(self.nodes), seed, p, adversary)
        for n in nodes:
            n.firmware = sw.firmware[n.id]
            n.unwatch()  # rule 4: built-in code only, nothing to watch
        return sw

    def _on_batch(self, sample: zs.Sample) -> None:
        c0 = time.thread_time()
        with self._lock:
            self._handle_batch(sample)
            self.cpu_batch_s += time.thread_time() - c0

    def _handle_batch(self, sample: zs.Sample) -> None:
        """One batch (rules 2-3), under the host's lock; answered in the form it came in."""
        data = zs.payload_bytes(sample)
        tick = None
        try:
            if self._seal is not None:
                tick, _, data = self._seal.open(self._tick_key, data)
            columns = columncodec.kind_of(data) == columncodec.KIND_FRAME_COLUMNS
            if columns:
                fb: FrameBatch | None = columncodec.decode_frames(data)
                frames: Sequence[TickFrame] = ()
            else:
                frames = framecodec.decode_tick_batch(data)
                fb = None
            ticks = {fb.tick} if fb is not None and len(fb) else {f.tick for f in frames}
            if tick is not None and ticks - {tick}:
                raise ProtocolError("sealed tick differs from the frames' tick")
        except ProtocolError:
            self.garbage += 1
            return
        if not ticks:
            return
        tick = min(ticks)
        assert self._pub is not None  # batches arrive only once declare() subscribed
        if tick == self._last_tick and self._last_out is not None:
            self._pub.put(self._last_out)  # rule 3: the world resent the batch, ours was lost
            return
        c0 = time.thread_time()
        cb, cmds = self._answer(fb, frames)
        self.cpu_step_s += time.thread_time() - c0
        if not cmds and cb is None:
            return
        garbage = self.garbage + sum(n.stats.garbage for n in self.nodes.values())
        try:
            if columns:
                out = columncodec.encode_commands(cb if cb is not None else CommandBatch.from_commands(tick, cmds),
                                                  garbage)
            else:
                made = cmds if cb is None else cb.commands()
                out = framecodec.encode_command_batch(list(made.values()), garbage)
        except ProtocolError as exc:
            first = frames[0] if frames else fb.take(np.zeros(1, np.int64)).frames()[0]  # type: ignore[union-attr]
            self.nodes[first.robot_id]._fail(first, exc)
            return
        if self._seal is not None:
            out = self._seal.seal(self._cmd_key, tick, out, self._sender)
        self._last_tick, self._last_out = tick, out
        self.batches += 1
        self._pub.put(out)

    def _answer(self, fb: FrameBatch | None, frames: Sequence[TickFrame]) -> tuple[CommandBatch | None,
                                                                                  dict[int, Command]]:
        """The batch's commands: one CommandBatch from the batched step, or each robot's Command."""
        if self.swarm is None:
            return None, self._step(fb.frames() if fb is not None else frames)
        if fb is None:
            if any(f.tick != frames[0].tick for f in frames):
                self.garbage += 1  # one batch, one tick
                return None, {}
            fb = FrameBatch.from_frames(frames)
        return self._step_swarm(self.swarm, fb), {}

    def _step(self, frames: Sequence[TickFrame]) -> dict[int, Command]:
        """Each robot's Firmware.step in turn (the reference path)."""
        cmds: dict[int, Command] = {}
        for f in frames:
            node = self.nodes.get(f.robot_id)
            cmd = node.step(f) if node is not None else None
            if cmd is None:
                self.garbage += node is None
                continue
            cmds[f.robot_id] = cmd
        return cmds

    def _step_swarm(self, sw: Swarm, fb: FrameBatch) -> CommandBatch | None:
        """Rule 2's checks per robot, then one Swarm.step_batch over the rows that pass them."""
        ok: list[int] = []
        nodes = self.nodes
        for i, rid in enumerate(fb.ids.tolist()):
            node = nodes.get(rid)
            if node is None:
                self.garbage += 1
            elif fb.tick <= node.last_tick or node.error is not None:
                node.stats.garbage += 1
            else:
                node.last_tick = fb.tick
                ok.append(i)
        if not ok:
            return None
        mine = fb if len(ok) == len(fb) else fb.take(np.array(ok, np.int64))
        try:
            cb = sw.step_batch(mine)
        except Exception as exc:  # noqa: BLE001 -- rule 4: a firmware bug stops the host's robots
            first = mine.take(np.zeros(1, np.int64)).frames()[0]
            for node in nodes.values():
                node._fail(first, exc)
            return None
        for rid in mine.ids.tolist():
            nodes[rid].stats.frames += 1
        return cb

    def close(self) -> None:
        """Release the host's keys; the robots' Firmware objects get the Swarm's state back
        (agent/swarm.py rule 2)."""
        self._keep.clear()
        if self.swarm is not None:
            self.swarm.sync()
