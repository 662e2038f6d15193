"""dsa_dots: the DSA firmware on a DOTS robot as ROS 2 nodes (docs/dots.md).

firmware_node  the unchanged agent/firmware.py Firmware behind rclpy (agent/dots_core.DotsCore)
tag_node       camera tag detections -> dsa_msgs/Observations (protocol/tags.py)
robot          both in one process (one executor), what the launch file and the tests run
"""
