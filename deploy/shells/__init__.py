"""Process shells: the I/O (Zenoh, threads, clocks, ROS 2, Rerun) around the pure cores."""
