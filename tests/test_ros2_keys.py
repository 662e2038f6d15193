"""protocol/ros2.py names: rmw_zenoh key expressions and the attachment, as rmw_zenoh reads them."""

from __future__ import annotations

import struct

import pytest
import zenoh
from zenoh import ext

from dsa.protocol import ros2
from dsa.protocol.ros2 import Attachment, Ros2Error
from tests.test_ros2_cdr import golden

TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


# --- key expressions --------------------------------------------------------------------------


def test_topic_names():
    assert ros2.topic_name("/robot_3", "cmd_vel") == "/robot_3/cmd_vel"
    assert ros2.topic_name("robot_3", "dsa/observations") == "/robot_3/dsa/observations"
    assert ros2.topic_name("/", "odom") == "/odom"
    assert ros2.topic_name("", "odom") == "/odom"
    assert ros2.topic_name("/robot_3", "/clock") == "/clock"  # absolute
    for bad in (("/robot 3", "odom"), ("/robot_3", ""), ("/robot_3", "od*m"), ("/3robot", "odom")):
        with pytest.raises(Ros2Error):
            ros2.topic_name(*bad)


def test_dds_type_names():
    assert ros2.dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert ros2.dds_type_name("nav_msgs/msg/Odometry") == "nav_msgs::msg::dds_::Odometry_"
    with pytest.raises(Ros2Error):
        ros2.dds_type_name("geometry_msgs/Twist")


def test_publication_key_is_rmw_zenohs():
    key = ros2.topic_key(0, "/robot_3/cmd_vel", ros2.TWIST)
    assert key == f"0/robot_3/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    assert ros2.topic_key(7, "/chatter", ros2.TWIST).startswith("7/chatter/geometry_msgs::msg::dds_::Twist_/RIHS01_")
    assert ros2.parse_topic_key(key) == (0, "/robot_3/cmd_vel", "geometry_msgs::msg::dds_::Twist_", TWIST_HASH)
    for bad in ("", "x/robot/cmd_vel/a::msg::dds_::B_/RIHS01_00", "0/cmd_vel/Twist/RIHS01_" + "0" * 64):
        with pytest.raises(Ros2Error):
            ros2.parse_topic_key(bad)
    with pytest.raises(Ros2Error):
        ros2.topic_key(0, "robot_3/cmd_vel", ros2.TWIST)  # not fully qualified
    with pytest.raises(Ros2Error):
        ros2.topic_key(300, "/cmd_vel", ros2.TWIST)


def test_subscription_key_matches_any_type_hash_of_that_topic_only():
    sub = zenoh.KeyExpr(ros2.subscription_key(0, "/robot_3/odom", ros2.ODOMETRY))
    assert str(sub) == "0/robot_3/odom/nav_msgs::msg::dds_::Odometry_/*"
    other_hash = "RIHS01_" + "ab" * 32
    for hit in (ros2.topic_key(0, "/robot_3/odom", ros2.ODOMETRY), ros2.topic_key(0, "/robot_3/odom", ros2.ODOMETRY,
                                                                                    other_hash)):
        assert sub.intersects(zenoh.KeyExpr(hit))
    for miss in (ros2.topic_key(0, "/robot_4/odom", ros2.ODOMETRY), ros2.topic_key(1, "/robot_3/odom", ros2.ODOMETRY),
                 ros2.topic_key(0, "/robot_3/odom", ros2.TWIST)):
        assert not sub.intersects(zenoh.KeyExpr(miss))


# --- the attachment ---------------------------------------------------------------------------


def test_attachment_golden_bytes():
    a = Attachment(1, 1_700_000_000_123_456_789, bytes(range(16)))
    b = ros2.encode_attachment(a)
    assert len(b) == ros2.ATTACHMENT_SIZE == 33
    assert b == struct.pack("<qqB", 1, 1_700_000_000_123_456_789, 16) + bytes(range(16))
    assert b == golden()["attachment_1_1700000000123456789_gid00-0f"]
    assert ros2.decode_attachment(b) == a


def test_attachment_is_what_zenoh_ext_serialises():
    # rmw_zenoh writes it with zenoh-ext's serializer: int64, int64, std::array<uint8_t, 16>
    # (a sequence: LEB128 length, then the bytes). The Python binding writes the same bytes.
    gid = bytes(range(100, 116))
    ref = ext.z_serialize((ext.Int64(42), ext.Int64(-5), gid)).to_bytes()
    assert ros2.encode_attachment(Attachment(42, -5, gid)) == ref
    seq, ts, g = ext.z_deserialize(tuple[ext.Int64, ext.Int64, bytes], zenoh.ZBytes(ref))
    assert (int(seq), int(ts), g) == (42, -5, gid)


def test_legacy_named_attachment_is_read():
    gid = bytes(16)
    legacy = ext.z_serialize(("sequence_number", ext.Int64(9), "source_timestamp", ext.Int64(123),
                              "source_gid", gid)).to_bytes()
    assert ros2.decode_attachment(legacy) == Attachment(9, 123, gid)


@pytest.mark.parametrize("bad", [None, b"", bytes(32), bytes(34), struct.pack("<qqB", 1, 2, 15) + bytes(16),
                                 b"\x0fsequence_number" + bytes(3)])
def test_malformed_attachments_raise(bad):
    with pytest.raises(Ros2Error):
        ros2.decode_attachment(bad)


def test_publication_counts_from_one_and_stamps():
    pub = ros2.Publication("0/x/cmd_vel/geometry_msgs::msg::dds_::Twist_/" + TWIST_HASH, ros2.TWIST,
                           ros2.make_gid("x"))
    a1 = ros2.decode_attachment(pub.attach(1000))
    a2 = ros2.decode_attachment(pub.attach(2000))
    assert (a1.sequence_number, a2.sequence_number) == (1, 2)
    assert (a1.source_timestamp, a2.source_timestamp) == (1000, 2000)
    assert a1.source_gid == a2.source_gid == ros2.make_gid("x") and len(a1.source_gid) == 16
    with pytest.raises(Ros2Error):
        ros2.encode_attachment(Attachment(1, 2, b"short"))


def test_both_key_styles_and_humble_hashes():
    assert ros2.topic_key(0, "/robot_3/cmd_vel", ros2.TWIST, style="ros2dds") == "robot_3/cmd_vel"
    assert ros2.subscription_key(5, "/robot_3/odom", ros2.ODOMETRY, style="ros2dds", bridge_namespace="/arena1") \
        == "arena1/robot_3/odom"
    humble = ros2.topic_key(0, "/robot_3/cmd_vel", ros2.TWIST, hash_=ros2.HASH_NOT_SUPPORTED)
    assert humble == "0/robot_3/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    assert ros2.parse_topic_key(humble)[3] == ros2.HASH_NOT_SUPPORTED
    with pytest.raises(ros2.Ros2Error):
        ros2.topic_key(0, "/robot_3/cmd_vel", ros2.TWIST, style="dds")


def test_named_layout_and_humble_gid_round_trip():
    a16 = ros2.Attachment(7, 1_700_000_000_123_456_789, bytes(range(16)))
    named = ros2.encode_attachment(a16, "named")
    assert len(named) == 77 and named[:16] == b"\x0fsequence_number"
    assert ros2.decode_attachment(named) == a16
    a24 = ros2.Attachment(7, 5, bytes(range(24)))
    compact = ros2.encode_attachment(a24)
    assert len(compact) == 41 and compact[16] == 24 and ros2.decode_attachment(compact) == a24
    assert ros2.decode_attachment(ros2.encode_attachment(a24, "named")) == a24
    with pytest.raises(ros2.Ros2Error):
        ros2.encode_attachment(ros2.Attachment(1, 1, bytes(20)))
    pub = ros2.Publication("robot_0/cmd_vel", ros2.TWIST, ros2.make_gid("x"), layout="none")
    assert pub.attach(1) is None and pub.seq == 1


def test_peers_presets():
    assert set(ros2.PEERS) == {"rmw_zenoh", "rmw_zenoh_named", "rmw_zenoh_humble", "ros2dds"}
    assert ros2.PEERS["ros2dds"].attachment == "none" and ros2.PEERS["rmw_zenoh_humble"].gid_size == 24
