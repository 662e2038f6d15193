"""The DOTS port's direct-Zenoh shell: the unchanged Firmware on a robot without ROS 2.

    ros2 launch dsa_dots dsa.launch.py robot_name:=robot_3     the ROS 2 node (deploy/ros2/dsa_dots)
    dsa dots robot --robot-id 3 --robots 5 ...                 this shell: ROS 2 topics over Zenoh
    python -m dsa dots robot --robot-id 3 ...                  (the same, as the systemd unit starts it)

The core, agent/dots_core.py's :class:`DotsCore`, is everything but the transport, and both
the ROS 2 node and this shell drive it with the same CDR bytes (protocol/ros2.py), so there is
one firmware and one set of message code; its module docstring states the rules (inputs,
outputs, radio, time, garbage). :class:`DotsShell` binds it to a Zenoh client session for
robots or laptops without ROS 2: it speaks rmw_zenoh's keys and attachments (either layout,
Humble's GID and missing type hashes) or zenoh-bridge-ros2dds's plain keys (``--peer``,
protocol/ros2.py), carries radio packets on ``dsa/<swarm>/radio/<dst>/<src>``, owns the
clock (t = synchronised system clock - shared epoch) and the control loop's thread.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TypedDict

from dsa.agent import graph_arrays
from dsa.agent.dots_core import (
    DotsCore,
    DotsError,
    DotsOptions,
    choose_epoch,
    missing_inputs,
    no_input_message,
)
from dsa.protocol import dots_radio as dk
from dsa.protocol import keys, ros2
from dsa.protocol.wire import ProtocolError
from dsa.shells import session as zs

# --- the Zenoh shell ---------------------------------------------------------------------------


class DotsShell:
    """One robot: its DotsCore bound to a Zenoh client session."""

    def __init__(self, opts: DotsOptions, clock_ns: Callable[[], int] | None = None) -> None:
        self.opts = opts
        self.id = keys.check_id(opts.robot_id)
        self.swarm = keys.check_swarm(opts.swarm)
        ns = opts.ns
        d = opts.domain
        peer = peer_of(opts)
        self.peer = peer
        kw = {"style": peer.style, "bridge_namespace": opts.bridge_namespace}
        hash_ = None if peer.hashes else ros2.HASH_NOT_SUPPORTED

        def sub(topic: str, msgtype: str) -> str:
            return ros2.subscription_key(d, ros2.topic_name(ns, topic), msgtype, **kw)

        def pub(topic: str, msgtype: str) -> ros2.Publication:
            key = ros2.topic_key(d, ros2.topic_name(ns, topic), msgtype, hash_=hash_, **kw)
            return ros2.Publication(key, msgtype, ros2.make_gid(f"{self.swarm}/{key}", peer.gid_size), peer.attachment)

        self.odom_key = sub(opts.odom_topic, ros2.ODOMETRY)
        self.compass_key = sub(opts.compass_topic, ros2.COMPASS)
        self.obs_key = sub(opts.obs_topic, ros2.OBSERVATIONS)
        self.cmd_pub = pub(opts.cmd_topic, ros2.TWIST)
        self.tel_pub = pub(opts.telemetry_topic, ros2.TELEMETRY)
        skew = round(opts.clock_skew * 1e9)
        self.clock_ns = clock_ns or (lambda: time.time_ns() + skew)
        self.core: DotsCore | None = None
        self.session: zs.Session | None = None
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.epoch_ns = 0
        self.offsets: list[dk.OffsetEstimate] = []
        self.warnings: list[str] = []
        self._keep: list = []
        self.cmd_publisher: zs.Publisher | None = None
        self.tel_publisher: zs.Publisher | None = None
        self._pending: list[tuple[str, bytes, bytes | None, int]] = []

    def log(self, msg: str) -> None:
        print(f"dots[{self.id}]: {msg}", file=sys.stderr, flush=True)

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)
        self.log(f"warning: {msg}")

    # --- lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        o = self.opts
        try:
            self.session = zs.open_session(zs.client_settings(o.connect,
                                                              connect_timeout_ms=int(o.odom_timeout * 1000)))
        except zs.ZError as exc:
            where = ", ".join(o.connect) or zs.endpoint()
            raise DotsError(f"cannot reach the Zenoh router at {where}: {exc}") from None
        s = self.session
        # Inputs are buffered until the core exists (the epoch is known after the time check).
        self._keep.append(s.declare_subscriber(self.odom_key, zs.direct_callback(self._on_odom)))
        self._keep.append(s.declare_subscriber(self.compass_key, zs.direct_callback(self._on_compass)))
        self._keep.append(s.declare_subscriber(self.obs_key, zs.direct_callback(self._on_obs)))
        self._keep.append(s.declare_subscriber(dk.radio_inbox(self.swarm, self.id), zs.direct_callback(self._on_radio)))
        self._keep.append(s.declare_queryable(dk.time_robot(self.swarm, self.id), zs.direct_callback(self._on_time)))
        replies = self.check_clock()
        self.epoch_ns, source = choose_epoch(replies, o.epoch, self.clock_ns())
        if source.startswith("UTC") and o.epoch is None:
            self.warn(f"no time service answered on {dk.time_all(self.swarm)}: epoch = {source}")
        elif o.verbose:
            self.log(f"epoch {self.epoch_ns / 1e9:.3f} from {source}")
        for name, r in replies.items():
            if r.epoch_ns and r.epoch_ns != self.epoch_ns:
                self.warn(f"{name} uses epoch {r.epoch_ns / 1e9:.3f}, we use {self.epoch_ns / 1e9:.3f} ({source}): "
                          "timesteps will not line up")
        with self.lock:
            self.core = DotsCore(o, self.epoch_ns, self.warn, attachments=self.peer.attachment != "none")
            for kind, a, b, now in self._pending:
                self._dispatch(kind, a, b, now)
            self._pending.clear()
        # DROP (Zenoh's default, stated): under load a control tick's cmd_vel may be lost, the next
        # one replaces it; the stop on exit blocks instead (_publish_stop)
        drop = zs.CongestionControl.DROP
        self.cmd_publisher = s.declare_publisher(self.cmd_pub.key, express=True, congestion_control=drop)
        self.tel_publisher = s.declare_publisher(self.tel_pub.key, express=True, congestion_control=drop)
        self._keep += [self.cmd_publisher, self.tel_publisher]

    def close(self) -> None:
        if self.session is not None and getattr(self, "cmd_publisher", None) is not None:
            try:  # leave the robot standing still
                self._publish_stop()
            except Exception:  # noqa: BLE001
                pass
        zs.close(self.session)
        self._keep.clear()

    # --- time -------------------------------------------------------------------------------

    def check_clock(self) -> dict[str, dk.TimeReply]:
        """Ask the time service; warn per responder whose clock is too far off. Returns replies."""
        o = self.opts
        own = dk.time_robot(self.swarm, self.id)
        assert self.session is not None, "open() first"
        samples: dict[str, list[dk.ClockSample]] = {}
        replies: dict[str, dk.TimeReply] = {}
        for _ in range(max(1, o.time_rounds)):
            t0 = self.clock_ns()
            for reply in self.session.get(dk.time_all(self.swarm), target=zs.QueryTarget.ALL,
                                          consolidation=zs.ConsolidationMode.NONE, timeout=o.time_timeout):
                t1 = self.clock_ns()
                if reply.ok is None:
                    continue
                name = str(reply.ok.key_expr)
                if name == own:
                    continue
                try:
                    r = dk.decode_time_reply(reply.ok.payload.to_bytes())
                except ProtocolError:
                    self.warn(f"malformed time reply from {name}: ignored")
                    continue
                replies[name] = r
                samples.setdefault(name, []).append(dk.ClockSample(t0, r.now_ns, t1))
            if not replies:
                break  # nobody there: do not wait for more rounds
        self.offsets = [dk.estimate_offset(n, s) for n, s in sorted(samples.items())]
        p = o.firmware_params()
        limit = o.max_clock_offset if o.max_clock_offset is not None else \
            dk.max_offset_for(p.t_node, p.sigma_position, p.v_fast)
        for w in dk.clock_warnings(self.offsets, limit):
            self.warn(w)
        if o.verbose:
            for e in self.offsets:
                self.log(f"clock offset to {e.responder}: {e.offset_s * 1e3:+.2f} ms (+-{e.uncertainty_s * 1e3:.2f})")
        return replies

    def _on_time(self, query) -> None:
        try:
            payload = dk.encode_time_reply(dk.TimeReply(self.clock_ns(), self.epoch_ns))
            query.reply(dk.time_robot(self.swarm, self.id), payload)
        except Exception:  # noqa: BLE001 -- never raise on Zenoh's thread
            pass

    # --- inputs (Zenoh receive thread) --------------------------------------------------------

    def _dispatch(self, kind: str, a, b, now: int) -> None:
        c = self.core
        assert c is not None  # called under the lock once the core exists (_input, open)
        if kind == "odom":
            c.on_odom(a, b, now)
        elif kind == "compass":
            c.on_compass(a, b, now)
        elif kind == "obs":
            c.on_observations(a, b, now)
        else:
            c.on_radio(a, b, now)

    def _input(self, kind: str, a, b) -> None:
        now = self.clock_ns()
        with self.lock:
            if self.core is None:
                if len(self._pending) < 1000:
                    self._pending.append((kind, a, b, now))
                return
            self._dispatch(kind, a, b, now)

    @staticmethod
    def _attachment(sample) -> bytes | None:
        att = sample.attachment
        return None if att is None else att.to_bytes()

    def _on_odom(self, sample) -> None:
        self._input("odom", zs.payload_bytes(sample), self._attachment(sample))

    def _on_compass(self, sample) -> None:
        self._input("compass", zs.payload_bytes(sample), self._attachment(sample))

    def _on_obs(self, sample) -> None:
        self._input("obs", zs.payload_bytes(sample), self._attachment(sample))

    def _on_radio(self, sample) -> None:
        self._input("radio", zs.key_of(sample), zs.payload_bytes(sample))

    # --- outputs ------------------------------------------------------------------------------

    def _publish_cmd(self, v: tuple[float, float]) -> None:
        now = self.clock_ns()
        _put(self.cmd_publisher, ros2.encode_twist(v[0], v[1]), self.cmd_pub.attach(now))

    def _publish_stop(self) -> None:
        """The zero cmd_vel on exit, which must arrive: the control loop's cmd_vel goes with
        congestion control DROP (a late command is worth less than the next one, and a loaded
        robot must not block its loop), so under load some are lost; this one blocks until
        Zenoh has queued it, and closing the session flushes the queue."""
        att = self.cmd_pub.attach(self.clock_ns())
        kw: _PutOptions = {} if att is None else {"attachment": att}
        assert self.session is not None  # close() calls this only with a session open
        self.session.put(self.cmd_pub.key, ros2.encode_twist(0.0, 0.0), congestion_control=zs.CongestionControl.BLOCK,
                         express=True, **kw)

    # --- the control loop ---------------------------------------------------------------------

    def wait_for_odom(self) -> None:
        """Wait for odom (and the compass, in the body frame); a one-line DotsError if they never come."""
        o = self.opts
        assert self.core is not None, "open() first"
        deadline = time.monotonic() + o.odom_timeout
        while time.monotonic() < deadline and not self.stop.is_set():
            with self.lock:
                missing = missing_inputs(self.core)
            if not missing:
                return
            time.sleep(0.02)
        if self.stop.is_set():
            return
        keys_ = {"odom": self.odom_key, "compass": self.compass_key}
        with self.lock:
            raise DotsError(no_input_message(self.core, [(m, keys_[m]) for m in missing_inputs(self.core)],
                                             f"check the robot's ROS 2 bridge, --peer ({o.peer}), "
                                             f"--namespace ({o.ns}) and --domain ({o.domain})"))

    def run(self) -> None:
        o = self.opts
        self.wait_for_odom()
        if self.stop.is_set():
            return
        assert self.core is not None and self.session is not None, "open() first"
        period = 1.0 / o.rate
        obs_check: float | None = time.monotonic() + max(1.0, o.obs_max_age)
        t_end = None if o.duration is None else time.monotonic() + o.duration
        next_t = time.monotonic()
        while not self.stop.is_set():
            now_m = time.monotonic()
            if t_end is not None and now_m >= t_end:
                break
            if now_m < next_t:
                self.stop.wait(next_t - now_m)
                continue
            if now_m - next_t > period:
                self.core.stats.late_ticks += 1
                next_t = now_m
            next_t += period
            with self.lock:
                out = self.core.tick(self.clock_ns())
                if obs_check is not None and now_m >= obs_check:
                    obs_check = None
                    if self.core.obs_rx_ns is None:
                        self.warn(f"no observations on {self.obs_key} within 1 s of odom: "
                                  "the robot senses nobody until they come")
            if out.frame is None:
                continue
            self._publish_cmd(out.cmd_vel)
            for pkt in out.tx:
                self.session.put(dk.radio_key(self.swarm, pkt.dst, pkt.src), pkt.payload, express=True)
            if out.telemetry is not None:
                payload = ros2.encode_telemetry(out.telemetry, self.opts.ns)
                _put(self.tel_publisher, payload, self.tel_pub.attach(self.clock_ns()))


class _PutOptions(TypedDict, total=False):
    """The optional keywords of a Zenoh put that are passed only when set."""

    attachment: bytes


def _put(publisher, payload: bytes, attachment: bytes | None) -> None:
    if attachment is None:
        publisher.put(payload)
    else:
        publisher.put(payload, attachment=attachment)


def peer_of(opts: DotsOptions) -> ros2.Peer:
    """The ``--peer`` preset with the ``--attachment`` override applied."""
    try:
        peer = ros2.PEERS[opts.peer]
    except KeyError:
        raise DotsError(f"peer {opts.peer!r}: use one of {', '.join(ros2.PEERS)}") from None
    if opts.attachment is not None:
        if opts.attachment not in ros2.ATTACHMENT_LAYOUTS:
            raise DotsError(f"attachment {opts.attachment!r}: use one of {', '.join(ros2.ATTACHMENT_LAYOUTS)}")
        peer = dataclasses.replace(peer, attachment=opts.attachment)
    return peer


def run_shell(opts: DotsOptions) -> int:
    """Run one robot until SIGTERM/SIGINT or ``duration``. Returns an exit code."""
    graph_arrays.warm(batched=False)  # compiled kernels loaded (or compiled, once per robot) before it starts
    shell = DotsShell(opts)

    def on_signal(signum, _frame) -> None:
        shell.stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    code = 0
    try:
        shell.open()
        if opts.verbose:
            shell.log(f"running at {opts.rate:g} Hz in {opts.ns}, swarm {opts.swarm!r}")
        shell.run()
    except (DotsError, ValueError) as exc:  # SettingsError is a ValueError
        shell.log(str(exc))
        code = 1
    finally:
        shell.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    if shell.core is not None and (opts.verbose or code):
        shell.log("stats " + json.dumps(shell.core.stats.as_dict(), sort_keys=True))
    return code


def check_options(opts: DotsOptions) -> None:
    """Fail at start on options the shell cannot run (ValueError, ProtocolError or DotsError, one
    line): the robot id, the swarm name, the namespace, the firmware settings, the peer."""
    keys.check_id(opts.robot_id)
    keys.check_swarm(opts.swarm)
    opts.ns  # noqa: B018 -- validates the namespace
    opts.firmware_params()
    peer_of(opts)
