"""ROS 2 nodes of the cell: thin shells over the ROS-free core."""
