"""Trajectory generation, supervisor, CTC and virtual-constraint control (ROS-free core), nodes and CLI."""
