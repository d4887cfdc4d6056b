"""Bags without ROS: the rosbag2 layout, writer, reader, recovery and message definitions."""
