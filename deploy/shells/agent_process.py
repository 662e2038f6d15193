"""The agent process: the unchanged Firmware bound to Zenoh by a small asyncio shell.

Rules:
1. The firmware is the same object the in-process runner drives: ``Firmware.step`` gets the
   decoded TickFrame and its Command is encoded and published as is. The shell adds nothing
   to the robot's behaviour: no clock reads, no retries, no reordering. With ``--batch`` the
   robots of the process step in one ``Swarm.step`` where it applies, the same bits
   (deploy/shells/batch_host.py).
2. Every sample is validated (protocol/framecodec.py); a malformed one, a frame for another
   robot or an old tick is counted as garbage and dropped, never raised. The count rides on
   every Command so the world can report it.
3. No Python thread per subscriber: samples arrive through direct callbacks on Zenoh's
   receive thread. Control samples are handed to the asyncio loop
   (``loop.call_soon_threadsafe``). Tick frames are stepped right there on the receive
   thread under the robot's lock (``dispatch="inline"``, the default: one thread wake-up
   fewer per tick) or handed to the loop as well (``dispatch="loop"``).
4. One process may host several robots (``--ids 3,4,5``); each has its own Firmware and its
   own Zenoh session, hence its own Zenoh identity and liveliness token.
5. Exit: on SIGTERM/SIGINT, on the world's "end" control message (exit 0), when the
   world's liveliness token goes away before the end (exit 1: the run was cut short), when
   the launcher that started it is gone (``--secret-stdin``: its stdin closes; exit 1), or
   when the world refuses it (another agent already runs its robot; exit 2). Sessions are
   always closed.
6. Frames are sealed (protocol/seal.py) with the swarm secret and the run id from the run
   config (itself sealed with the secret): a frame that does not verify is garbage, and so
   is one whose tick is not newer than the last one stepped (a replay). The secret comes
   from the launcher on stdin, from --secret-file or from $DSA_SECRET, never from argv.

Startup of one robot: open a client session -> ask the world for the run config
(``dsa/<swarm>/config``: seed and firmware settings) -> build the Firmware -> subscribe to
``tick/<id>``, ``control`` and ``refused/<id>`` -> declare the publisher ``cmd/<id>`` ->
make sure no other agent holds ``alive/<id>`` -> declare the liveliness token ``alive/<id>``
(the world counts the robot as joined when it sees it).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from dsa.agent.adversaries import make_firmware
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol import acl, framecodec, gcpolicy, keys
from dsa.protocol import seal as sealing
from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.frames import Command
from dsa.protocol.wire import ProtocolError
from dsa.shells import session as zs
from dsa.shells import step_watch
from dsa.shells.batch_host import BatchHost

DISPATCH = ("inline", "loop")


@dataclass
class NodeStats:
    frames: int = 0
    """Tick frames stepped."""
    garbage: int = 0
    """Samples counted and dropped: malformed, for another robot, or not newer than the last."""
    bytes_in: int = 0
    bytes_out: int = 0
    resent: int = 0
    """Commands sent again because the world sent their tick's frame again (it lost ours)."""


@dataclass
class AgentOptions:
    swarm: str = keys.DEFAULT_SWARM
    connect: Sequence[str] = ()
    lease_ms: int | None = None
    config_timeout: float = 60.0
    """How long to wait for the world's run config [s] (the world may start later)."""
    verbose: bool = False
    batch: bool = False
    """Batch the frames and commands of all robots of this process into one message each way
    per tick, and step them in one call where it applies (deploy/shells/batch_host.py); needs
    a contiguous id range."""
    dispatch: str = "inline"
    """Where a tick frame is stepped: ``inline`` on Zenoh's receive thread (one wake-up fewer
    per tick: measured ~25% less CPU per agent), or ``loop``: handed to the asyncio loop with
    call_soon_threadsafe. Results are the same; control messages always go through the loop."""
    overrides: dict = field(default_factory=dict)
    """Firmware settings that override the world's (for experiments; normally empty)."""
    secret: bytes = field(default=b"", repr=False)
    """The swarm secret (protocol/seal.py); b"" when the world has none."""
    lifeline: bool = False
    """Exit when stdin closes (the launcher that holds its other end is gone)."""
    tls_dir: str | None = None
    """Mutual TLS with robot <id>'s certificate from this directory (``robot-<id>.pem``,
    ``.key``, ``ca.pem``: `dsa certs bundle`); None = plain TCP."""

    def tls(self, robot_id: int) -> zs.TLSSettings | None:
        """Robot ``robot_id``'s TLS settings (SettingsError if its files are not there)."""
        return zs.TLSSettings.from_dir(self.tls_dir, acl.robot_name(robot_id)) if self.tls_dir else None


class Refused(Exception):
    """The world (or a live token) says another agent already runs this robot."""


WORLD_LEFT = "the world went away before the end of the run"
LAUNCHER_GONE = "the launcher that started this agent is gone"


def _log(msg: str) -> None:
    print(f"agent: {msg}", file=sys.stderr, flush=True)


def open_config(data: bytes, swarm: str, secret: bytes) -> dict:
    """The run config from the world's reply: sealed with the secret (or plain, from a world
    run with --no-seal). ProtocolError if it does not verify or decode."""
    if data[:2] == sealing.MAGIC:
        try:
            _, _, data = sealing.Seal(secret).open(keys.config(swarm), data)
        except ProtocolError:
            raise ProtocolError("the run config does not verify with this agent's secret: give the world's "
                                f"secret with --secret-file or ${sealing.SECRET_ENV}") from None
    return framecodec.decode_config(data)


def fetch_config(session: zs.Session, swarm: str, timeout: float,
                 cancelled: threading.Event | None = None, secret: bytes = b"") -> dict:
    """Ask the world for the run config; retries until ``timeout`` [s]. Blocking."""
    deadline = time.monotonic() + timeout
    last_err = "no world answered"
    while cancelled is None or not cancelled.is_set():
        for reply in session.get(keys.config(swarm), timeout=1.0):
            if reply.ok is None:
                last_err = "world replied with an error"
                continue
            try:
                return open_config(reply.ok.payload.to_bytes(), swarm, secret)
            except ProtocolError as exc:
                last_err = f"bad config: {exc}"
        if time.monotonic() > deadline:
            raise TimeoutError(f"no run config from swarm {swarm!r} within {timeout:g} s ({last_err})")
        time.sleep(0.1)
    raise InterruptedError("cancelled")


class AgentNode:
    """One robot: its Firmware, its Zenoh session and its counters."""

    def __init__(self, robot_id: int, opts: AgentOptions, done: asyncio.Event) -> None:
        self.id = keys.check_id(robot_id)
        self.opts = opts
        self.swarm = keys.check_swarm(opts.swarm)
        self.done = done
        self.stats = NodeStats()
        self.session: zs.Session | None = None
        self.firmware: Firmware | None = None
        self.seed = 0
        self.params: FirmwareParams | None = None
        self.adversary: str | None = None
        """The run's seed, this robot's settings and adversary kind (from the run config, at open)."""
        self._watch: step_watch.StepWatch | None = None
        self.last_tick = -1
        self.end_reason = ""
        self.error: BaseException | None = None
        self.cancelled = threading.Event()
        self._lock = threading.Lock()
        self._inline = opts.dispatch == "inline"
        self._keep: list = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pub: zs.Publisher | None = None
        self._tick_key = keys.tick(self.swarm, self.id)
        self._control_key = keys.control(self.swarm)
        self._cmd_key = keys.cmd(self.swarm, self.id)
        self._refused_key = keys.refused(self.swarm, self.id)
        self.sender = sealing.new_sender()
        """This agent's incarnation: the world binds the robot to it."""
        self.seal: sealing.Seal | None = None
        self.refused = False
        self._last_out: bytes | None = None
        """The last command sent (sealed bytes), sent again if the world resends its frame."""

    # --- lifecycle (blocking parts run in an executor thread) ------------------------------

    def open(self, loop: asyncio.AbstractEventLoop, token: bool = True) -> None:
        """Open the session, fetch the config, build the firmware, declare everything
        (the liveliness token last, and only with ``token``: see :meth:`declare_token`)."""
        self._loop = loop
        o = self.opts
        self.session = zs.open_session(zs.client_settings(o.connect, lease_ms=o.lease_ms,
                                                          connect_timeout_ms=int(o.config_timeout * 1000),
                                                          tls=o.tls(self.id)))
        try:
            cfg = fetch_config(self.session, self.swarm, o.config_timeout, self.cancelled, o.secret)
        except TimeoutError as exc:
            if o.tls_dir:  # connected, and the router drops everything: the certificate has no rights
                raise TimeoutError(f"{exc}; over TLS this also means the router knows no valid certificate "
                                   f"named {acl.robot_name(self.id)}[.N] (revoked?) for swarm {self.swarm!r}") from None
            raise
        sc = cfg.get("seal")
        self.seal = sealing.Seal(o.secret, bytes.fromhex(sc["run_id"])) if sc else None
        fw_settings = dict(cfg.get("firmware", {}))
        fw_settings.update(o.overrides)
        params = FirmwareParams.from_dict(fw_settings)
        ids = cfg.get("robot_ids", ())
        if ids and self.id not in ids:
            raise ValueError(f"robot {self.id} is not in swarm {self.swarm!r} (ids {min(ids)}..{max(ids)})")
        adversary = {int(i): str(kind) for i, kind in cfg.get("adversaries", ())}.get(self.id)
        self._watch = step_watch.agent_watch(self, cfg)  # the run's plugins installed here, and the step budget
        self.seed, self.params, self.adversary = int(cfg["seed"]), params, adversary
        self.firmware = make_firmware(self.id, self.seed, params, adversary)
        s = self.session
        cb = zs.direct_callback(self._on_sample)
        self._keep.append(s.declare_subscriber(self._tick_key, cb))
        self._keep.append(s.declare_subscriber(self._control_key, cb))
        self._keep.append(s.declare_subscriber(self._refused_key, cb))
        self._keep.append(s.liveliness().declare_subscriber(
            keys.world_alive(self.swarm), zs.direct_callback(self._on_world), history=True))
        self._pub = s.declare_publisher(self._cmd_key, express=True,
                                        congestion_control=zs.CongestionControl.BLOCK)
        self._keep.append(self._pub)
        if token:
            self.declare_token()

    def unwatch(self) -> None:
        """Stop this robot's step watch: its steps run built-in code only from now on (a
        batching host's one Swarm.step), and an idle watch thread per robot costs the stepping
        thread the GIL."""
        if self._watch is not None:
            self._watch.stop()
            self._watch = None

    def check_free(self) -> None:
        """Refused if another agent's token for this robot is live (a second agent, same id)."""
        assert self.session is not None, "open() first"
        replies = [r for r in self.session.liveliness().get(keys.alive(self.swarm, self.id), timeout=1.0)
                   if r.ok is not None]
        if replies:
            raise Refused(f"robot {self.id} of swarm {self.swarm!r} is already run by another agent: "
                          "this one is refused (give it another --id)")

    def declare_token(self) -> None:
        """Join: the world drives this robot once it sees the token."""
        self.check_free()
        assert self.session is not None, "open() first"
        self._keep.append(self.session.liveliness().declare_token(keys.alive(self.swarm, self.id)))

    def close(self) -> None:
        zs.close(self.session)
        self._keep.clear()

    # --- Zenoh receive thread: hand over to the loop, nothing else -------------------------

    def _on_sample(self, sample: zs.Sample) -> None:
        if self._inline and zs.key_of(sample) == self._tick_key:
            self._handle(self._tick_key, zs.payload_bytes(sample))
            return
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self._handle, zs.key_of(sample), zs.payload_bytes(sample))
        except RuntimeError:  # loop closed while we were here
            pass

    def _on_world(self, sample: zs.Sample) -> None:
        if sample.kind == zs.SampleKind.DELETE and self._loop is not None and not self._loop.is_closed():
            self._end_threadsafe(WORLD_LEFT)

    # --- the loop ------------------------------------------------------------------------

    def _end(self, reason: str) -> None:
        """(loop thread)"""
        if not self.end_reason:
            self.end_reason = reason
        self.done.set()

    def _end_threadsafe(self, reason: str) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._end, reason)
            except RuntimeError:
                pass

    def _handle(self, key: str, data: bytes) -> None:
        """One sample (receive thread or loop thread): validate, step, publish."""
        with self._lock:
            self._handle_locked(key, data)

    def step(self, frame) -> Command | None:
        """Step the firmware on a decoded frame (any thread); None if the frame is dropped."""
        with self._lock:
            return self._step_locked(frame)

    def _step_locked(self, frame) -> Command | None:
        st = self.stats
        if frame.robot_id != self.id or frame.tick <= self.last_tick or self.error is not None:
            st.garbage += 1
            return None
        self.last_tick = frame.tick
        try:
            assert self.firmware is not None, "open() first"
            cmd = step_watch.timed_step(self._watch, self.firmware, frame)
        except Exception as exc:  # noqa: BLE001 -- a firmware bug: stop this robot, report, exit non-zero
            self._fail(frame, exc)
            return None
        st.frames += 1
        return cmd

    def _fail(self, frame, exc: BaseException) -> None:
        self.error = exc
        self._end_threadsafe(str(exc) if isinstance(exc, PluginError) else f"firmware error at tick {frame.tick}: "
                             f"{type(exc).__name__}: {exc}")

    def _unseal(self, key: str, data: bytes) -> tuple[int | None, bytes | None]:
        """(sealed tick, payload); (None, None) if the seal does not verify (counted)."""
        if self.seal is None:
            return None, data
        try:
            tick, _, payload = self.seal.open(key, data)
        except ProtocolError:
            self.stats.garbage += 1
            return None, None
        return tick, payload

    def _handle_locked(self, key: str, data: bytes) -> None:
        st = self.stats
        st.bytes_in += len(data)
        if key == self._tick_key:
            tick, payload = self._unseal(key, data)
            if payload is None:
                return
            try:
                frame = framecodec.decode_tick(payload)
            except ProtocolError:
                st.garbage += 1
                return
            if tick is not None and frame.tick != tick:
                st.garbage += 1
                return
            if frame.tick == self.last_tick and self._last_out is not None and self.error is None:
                st.resent += 1  # the world sent it again: our command was lost, send it again
                assert self._pub is not None  # a tick arrives only once open() declared it
                self._pub.put(self._last_out)
                return
            cmd = self._step_locked(frame)
            if cmd is None:
                return
            try:
                out = framecodec.encode_command(cmd, st.garbage)
            except ProtocolError as exc:
                self._fail(frame, exc)
                return
            if self.seal is not None:
                out = self.seal.seal(self._cmd_key, cmd.tick, out, self.sender)
            st.bytes_out += len(out)
            self._last_out = out
            assert self._pub is not None
            self._pub.put(out)
        elif key == self._control_key:
            _, payload = self._unseal(key, data)
            if payload is None:
                return
            try:
                ctl = framecodec.decode_control(payload)
            except ProtocolError:
                st.garbage += 1
                return
            if ctl.kind == framecodec.CONTROL_END:  # control samples always come through the loop
                self._end(ctl.reason or "run ended")
        elif key == self._refused_key:
            _, payload = self._unseal(key, data)
            if payload is not None and payload == self.sender:
                self.refused = True
                self._end(f"robot {self.id} of swarm {self.swarm!r} is already run by another agent: "
                          "this one is refused (give it another --id)")
        else:
            st.garbage += 1


def explain_connect_errors() -> None:
    """Say why a TLS connection fails (Zenoh tells only at DEBUG): one stderr line per reason."""
    seen: set[tuple[str, str]] = set()

    def on_line(line: str) -> None:
        err = acl.connect_error(line)
        if err is not None and err not in seen:
            seen.add(err)
            _log(f"cannot connect to {err[0]}: {err[1]}")

    zs.LogTap.get(acl.CLIENT_LOG_DIRECTIVES).subscribe(on_line)


async def run_agents(ids: Sequence[int], opts: AgentOptions) -> int:
    """Run robots ``ids`` in this process until the run ends. Returns an exit code."""
    if opts.tls_dir:
        explain_connect_errors()
    loop = asyncio.get_running_loop()
    done = asyncio.Event()
    interrupted: list[str] = []

    def on_signal(name: str) -> None:
        interrupted.append(name)
        done.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_signal, sig.name)
    nodes = [AgentNode(i, opts, done) for i in ids]
    if opts.lifeline:
        def gone() -> None:
            for n in nodes:
                if not n.end_reason:
                    n.end_reason = LAUNCHER_GONE
            done.set()

        def watch() -> None:  # os.read, not sys.stdin: no buffer lock held at interpreter exit
            try:
                while os.read(0, 4096):
                    pass
            except OSError:
                pass
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(gone)

        threading.Thread(target=watch, name="agent-lifeline", daemon=True).start()
    host = BatchHost(nodes) if opts.batch else None
    code = 0
    try:
        for node in nodes:
            open_task = _in_daemon_thread(loop, node.open, loop, host is None)
            waiter = asyncio.ensure_future(done.wait())
            finished, _ = await asyncio.wait({open_task, waiter}, return_when=asyncio.FIRST_COMPLETED)
            if open_task not in finished:  # signalled (or launcher gone) while opening
                node.cancelled.set()
                # opening may be stuck reaching a router that is gone: wait a little, then leave
                # it to its daemon thread (the process exits without it)
                await asyncio.wait({open_task}, timeout=OPEN_GRACE_S)
                if not open_task.done():
                    _abandoned.append(node.id)
                break
            waiter.cancel()
            open_task.result()
            if opts.verbose and host is None:
                _log(f"robot {node.id} joined swarm {opts.swarm!r}")
        else:
            if host is not None:  # host token first, so the world batches from the first tick
                assert nodes[0].session is not None  # every node opened (the loop above did not break)
                host.declare(nodes[0].session, opts.swarm)
                for node in nodes:
                    node.declare_token()
                if opts.verbose:
                    how = "one Swarm.step" if host.swarm is not None else "each Firmware.step"
                    _log(f"robots {host.first}-{host.last} joined swarm {opts.swarm!r} (batched: {how})")
            with gcpolicy.run_loop():  # start-up objects frozen, rarer young collections (protocol/gcpolicy.py)
                await done.wait()
    except (Refused, SettingsError) as exc:  # another agent runs it; this run's plugins are not installed here
        _log(str(exc))
        code = 2
    except Exception as exc:  # noqa: BLE001 -- one line to stderr, non-zero exit
        _log(f"{type(exc).__name__}: {exc}")
        code = 1
    finally:
        if host is not None:
            host.close()
        for node in nodes:
            node.close()
        for node in nodes:
            if node.error is not None:
                _log(f"robot {node.id}: {node.end_reason}")
                code = 1
        if code == 0 and not interrupted:
            if any(n.refused for n in nodes):
                _log(next(n.end_reason for n in nodes if n.refused))
                code = 2
            elif any(n.end_reason in (WORLD_LEFT, LAUNCHER_GONE) for n in nodes):
                why = next(n.end_reason for n in nodes if n.end_reason in (WORLD_LEFT, LAUNCHER_GONE))
                _log(f"robots {','.join(str(n.id) for n in nodes)}: {why}")
                code = 1
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)
    if opts.verbose:
        why = next((n.end_reason for n in nodes if n.end_reason), interrupted[0] if interrupted else "-")
        for node in nodes:
            s = node.stats
            _log(f"robot {node.id}: {s.frames} frames, {s.garbage} garbage dropped, end: {node.end_reason or why}")
    if host is not None and host.batches:  # one line per batching process (`dsa run --agent-logs DIR` keeps it)
        k = 1e3 / host.batches
        _log(f"robots {host.first}-{host.last}: {host.batches} batches, receive-thread CPU per batch "
             f"{host.cpu_batch_s * k:.2f} ms, of it stepping {host.cpu_step_s * k:.2f} ms "
             f"({'one Swarm.step' if host.swarm is not None else 'each Firmware.step'})")
    return code


OPEN_GRACE_S = 3.0
"""Wall seconds a robot still opening its session gets to finish once the agent is told to stop."""
_abandoned: list[int] = []


def _in_daemon_thread(loop: asyncio.AbstractEventLoop, fn, *args) -> asyncio.Future:
    """Run a blocking call in a daemon thread (unlike the default executor, whose threads the
    interpreter waits for at exit: a session open stuck on a vanished router would hold the
    process for its whole connect timeout)."""
    fut = loop.create_future()

    def settle(result, exc) -> None:
        if not fut.done():
            if exc is not None:
                fut.set_exception(exc)
            else:
                fut.set_result(result)

    def target() -> None:
        try:
            r, e = fn(*args), None
        except BaseException as exc:  # noqa: BLE001 -- handed to the awaiting loop
            r, e = None, exc
        with contextlib.suppress(RuntimeError):  # the loop is gone: nobody waits any more
            loop.call_soon_threadsafe(settle, r, e)

    threading.Thread(target=target, name="agent-open", daemon=True).start()
    return fut


def main(ids: Sequence[int], opts: AgentOptions) -> int:
    """Run robots ``ids`` to the end of the run; an exit code. `dsa agent` (deploy/cli/agent.py)
    makes the options from its flags and checks them (check_tls) first."""
    code = asyncio.run(run_agents(ids, opts))
    if _abandoned:  # a session still opening in a daemon thread: do not wait for it at exit
        sys.stderr.flush()
        os._exit(code)
    return code


def check_tls(ids: Sequence[int], opts: AgentOptions) -> None:
    """Fail at start (SettingsError) if TLS and the endpoints disagree, a robot's certificate
    is missing, or --batch is asked with TLS: a batching host would receive all its robots'
    frames under one robot's certificate, which the access control forbids (protocol/acl.py)."""
    if opts.tls_dir and opts.batch:
        raise SettingsError("--batch is not available with --tls: each robot keeps its own certificate")
    for rid in ids:
        try:
            zs.build_config(zs.client_settings(opts.connect, tls=opts.tls(rid)))
        except ValueError as exc:
            raise SettingsError(str(exc)) from None
