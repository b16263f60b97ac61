"""Bag I/O and analysis (ROS-free): rosbag2 bags in mcap or sqlite3, read and written."""
