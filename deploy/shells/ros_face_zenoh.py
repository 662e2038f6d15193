"""The ROS 2 face over Zenoh: rmw_zenoh's keys, CDR and attachments on a Zenoh session.

What a robot's Zenoh shell (deploy/shells/dots_zenoh.py) or an rmw_zenoh node sees: every
simulated robot's topics under its namespace, as rmw_zenoh writes them (protocol/ros2_keys.py),
the robots' radio counted on ``dsa/<swarm>/radio/**``, and the time service on
``dsa/<swarm>/time/arena`` that gives the epoch (deploy/shells/ros_face.py rules 1 and 3).
The robots live on the wall clock here, so there is no /clock.
"""

from __future__ import annotations

import time

from dsa.protocol import dots_radio as dk
from dsa.protocol import ros2
from dsa.protocol.wire import ProtocolError
from dsa.world.dots_face import FaceLink


class ZenohTransport:
    """rmw_zenoh's keys, CDR and attachments over a Zenoh session (for the direct-Zenoh shell, deploy/shells/dots_zenoh.py)."""

    expects_attachments = True

    def __init__(self, face: FaceLink) -> None:
        from dsa.shells import session as zs

        self.zs = zs
        self.face = face
        o = face.o
        st = zs.client_settings(o.connect) if o.connect and not o.listen else zs.router_settings(o.listen)
        self.session = s = zs.open_session(st)
        self._keep: list = []
        self._pubs: dict[tuple[int, str], tuple] = {}
        d = o.domain
        for rid in face.ids:
            ns = face.ns(rid)
            for channel, (topic, msgtype) in face.channels.items():
                key = ros2.topic_key(d, ros2.topic_name(ns, topic), msgtype)
                pub = ros2.Publication(key, msgtype, ros2.make_gid(f"face/{key}"))
                zp = s.declare_publisher(key, express=True)
                self._keep.append(zp)
                self._pubs[(rid, channel)] = (pub, zp)
            ckey = ros2.subscription_key(d, ros2.topic_name(ns, o.cmd_topic), ros2.TWIST)
            tkey = ros2.subscription_key(d, ros2.topic_name(ns, o.telemetry_topic), ros2.TELEMETRY)
            self._keep.append(s.declare_subscriber(ckey, zs.direct_callback(
                lambda smp, r=rid: face.on_cmd(r, zs.payload_bytes(smp), self._att(smp), True))))
            self._keep.append(s.declare_subscriber(tkey, zs.direct_callback(
                lambda smp, r=rid: face.on_tel(r, zs.payload_bytes(smp), self._att(smp), True))))
        self._keep.append(s.declare_subscriber(dk.radio_all(face.swarm), zs.direct_callback(self._on_radio)))
        self._keep.append(s.declare_queryable(dk.time_arena(face.swarm), zs.direct_callback(self._on_time)))

    @staticmethod
    def _att(sample) -> bytes | None:
        return None if sample.attachment is None else sample.attachment.to_bytes()

    def publish_clock(self, now_ns: int) -> None:
        """The Zenoh path runs on the system clock."""

    def publish(self, rid: int, channel: str, payload: bytes) -> None:
        pub, zp = self._pubs[(rid, channel)]
        zp.put(payload, attachment=pub.attach(time.time_ns()))

    def _on_radio(self, sample) -> None:
        try:
            _, src = dk.parse_radio_key(self.face.swarm, self.zs.key_of(sample))
        except ProtocolError:
            self.face.on_radio_foreign()
            return
        data = self.zs.payload_bytes(sample)
        self.face.on_radio(src, data, len(data))

    def _on_time(self, query) -> None:
        try:
            query.reply(dk.time_arena(self.face.swarm),
                        dk.encode_time_reply(dk.TimeReply(time.time_ns(), self.face.epoch_ns)))
        except Exception:  # noqa: BLE001 -- never raise on Zenoh's thread
            pass

    def close(self) -> None:
        self.zs.close(self.session)
        self._keep.clear()
