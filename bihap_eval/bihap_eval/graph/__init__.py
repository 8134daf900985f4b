"""Running node executables as one ROS graph (experiments, the demo, the station, tests/)."""
