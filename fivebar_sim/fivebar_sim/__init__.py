"""Five-bar plant: kinematics, closed-chain dynamics and sensors (ROS-free core) and the plant node."""
