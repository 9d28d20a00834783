"""Bags: rosbag2-profile MCAP writing, fast reading, analysis, replay, recovery."""
