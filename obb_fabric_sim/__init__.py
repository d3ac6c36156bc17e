"""Digital twin of the robot cell: cloth physics, depth camera, robot, data collection."""
