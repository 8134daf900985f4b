# Parameters of bihap_policy/policy_node for `ros2 launch bihap_policy policy_node.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /policy_node <name>` lists them with units). Units: SI.
policy_node:
  ros__parameters:
    # TODO(bihap_policy): draft names inferred from DESIGN.md; align with policy_node.py
    checkpoint: ""            # path of the trained checkpoint (policy + normaliser statistics)
    deterministic: true       # no exploration noise
