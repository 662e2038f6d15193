"""One DOTS robot's DSA nodes: ``ros2 launch dsa_dots dsa.launch.py robot_name:=robot_3 robots:=10``.

``behaviour:=NAME`` picks the behaviour plugin by name: rw, sf, ke or any installed distribution's
(`dsa plugins`, docs/plugins.md); the robot must have that distribution installed.

robot_name is DOTS's: the robot's namespace, whose digits are its robot (tag) id. The firmware
node and the tag node run in that namespace, as two nodes, or in one process with
``compose:=true`` (what the tests run: tests/test_ros_swarm.py).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = {
    "robot_name": ("robot_0", "DOTS robot name = namespace; its digits are the robot id"),
    "robots": ("10", "swarm size, the same on every robot"),
    "seed": ("1", "firmware seed, the same on every robot"),
    "behaviour": ("rw", "behaviour plugin by name: rw, sf, ke or an installed one's (`dsa plugins`)"),
    "swarm": ("default", "swarm name: radio topics /dsa/<swarm>/radio/robot_<id>, epoch /dsa/<swarm>/epoch"),
    "firmware": ("", "further firmware settings, name=value,name=value"),
    "plugin_timeout": ("1.0", "seconds a control tick may take before the node stops, naming the plugin; 0: never"),
    "cameras": ("4", "cameras around the body (camN_tags)"),
    "compose": ("false", "both nodes in one process"),
    "log_level": ("info", "debug, info, warn, error"),
}


def generate_launch_description():
    cfg = {name: LaunchConfiguration(name) for name in ARGS}
    common = {"robots": cfg["robots"], "seed": cfg["seed"], "swarm": cfg["swarm"]}
    log = ["--ros-args", "--log-level", cfg["log_level"]]
    firmware = {**common, "behaviour": cfg["behaviour"], "firmware": cfg["firmware"],
                "plugin_timeout": cfg["plugin_timeout"]}
    tags = {"cameras": cfg["cameras"]}
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=d, description=h) for name, (d, h) in ARGS.items()),
        Node(package="dsa_dots", executable="firmware_node", name="dsa_firmware", namespace=cfg["robot_name"],
             parameters=[firmware], arguments=log, output="screen", condition=UnlessCondition(cfg["compose"])),
        Node(package="dsa_dots", executable="tag_node", name="dsa_tags", namespace=cfg["robot_name"],
             parameters=[tags], arguments=log, output="screen", condition=UnlessCondition(cfg["compose"])),
        Node(package="dsa_dots", executable="robot", namespace=cfg["robot_name"],
             parameters=[firmware, tags], arguments=log, output="screen", condition=IfCondition(cfg["compose"])),
    ])
