"""rosbag2-layout MCAP bags: writing, reading and replay without ROS."""
