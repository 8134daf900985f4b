# Parameters of bihap_eval/simulated_operator for `ros2 launch bihap_eval simulated_operator.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /simulated_operator <name>` lists them with units). Units: SI.
simulated_operator:
  ros__parameters:
    # TODO(bihap_eval operator): draft names inferred from DESIGN.md; align with operator_node.py
    reaction_delay: 0.2       # s
