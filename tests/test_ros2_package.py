"""The ROS 2 package tree (deploy/ros2): dsa_msgs's .msg files are protocol/ros2.py's definitions,
the manifests name what the code imports, the launch file takes DOTS's robot_name. No ROS needed."""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from dsa.protocol import ros2

ROOT = Path(__file__).resolve().parent.parent
ROS2 = ROOT / "deploy" / "ros2"


def test_msg_files_are_the_definitions_the_port_registers():
    files = sorted((ROS2 / "dsa_msgs" / "msg").glob("*.msg"))
    ours = {t.split("/")[-1]: text for t, text in ros2.MSG_DEFINITIONS.items()}
    assert {f.stem for f in files} == set(ours)
    for f in files:
        assert f.read_text() == ours[f.stem], f.name
    cmake = (ROS2 / "dsa_msgs" / "CMakeLists.txt").read_text()
    for f in files:
        assert f'"msg/{f.name}"' in cmake


def test_manifests():
    msgs = ET.parse(ROS2 / "dsa_msgs" / "package.xml").getroot()
    assert msgs.findtext("name") == "dsa_msgs"
    assert msgs.find("member_of_group").text == "rosidl_interface_packages"
    assert {d.text for d in msgs.findall("depend")} == {"std_msgs", "geometry_msgs"}
    dots = ET.parse(ROS2 / "dsa_dots" / "package.xml").getroot()
    assert dots.findtext("name") == "dsa_dots" and dots.find("export/build_type").text == "ament_python"
    deps = {d.text for d in dots.findall("exec_depend")}
    assert {"rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "dsa_msgs", "launch_ros"} <= deps
    assert (ROS2 / "dsa_dots" / "resource" / "dsa_dots").exists()
    setup = (ROS2 / "dsa_dots" / "setup.py").read_text()
    for exe, mod in (("firmware_node", "firmware_node"), ("tag_node", "tag_node"), ("robot", "robot")):
        assert f"{exe} = dsa_dots.{mod}:main" in setup
        assert (ROS2 / "dsa_dots" / "dsa_dots" / f"{mod}.py").exists()


def test_launch_file_takes_robot_name_and_starts_both_nodes():
    src = (ROS2 / "dsa_dots" / "launch" / "dsa.launch.py").read_text()
    tree = ast.parse(src)
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    assert '"robot_name"' in src and 'namespace=cfg["robot_name"]' in src
    assert set(re.findall(r'executable="(\w+)"', src)) == {"firmware_node", "tag_node", "robot"}


def test_robot_id_from_the_namespace():
    import sys

    sys.path.insert(0, str(ROS2 / "dsa_dots"))
    try:
        from dsa_dots.node_params import id_from_namespace, parse_settings, resolve_robot_id
    finally:
        sys.path.pop(0)
    assert id_from_namespace("/robot_3") == 3 and id_from_namespace("/arena/dots12") == 12
    assert id_from_namespace("/dots") is None and id_from_namespace("/") is None
    assert resolve_robot_id("/robot_3", -1) == 3 and resolve_robot_id("/dots", 5) == 5
    for ns, given in (("/robot_3", 4), ("/dots", -1)):
        try:
            resolve_robot_id(ns, given)
        except ValueError as exc:
            assert "\n" not in str(exc)
        else:
            raise AssertionError((ns, given))
    assert parse_settings("t_message=0.2, comms_dwell=1,reanchor=belief") == {
        "t_message": 0.2, "comms_dwell": 1, "reanchor": "belief"}
