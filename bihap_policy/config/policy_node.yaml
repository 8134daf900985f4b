# Parameters of bihap_policy/policy_node for `ros2 launch bihap_policy policy_node.launch.py` (full ROS installs).
# Units: SI. `ros2 param describe /policy_node <name>` lists every parameter with its range.
policy_node:
  ros__parameters:
    checkpoint: ""          # policy.pt or training checkpoint; empty: the shipped policy (bihap_policy/data/rotate_z)
    torch_threads: 1        # torch intra-op threads for inference
    target_timeout: 0.5     # s: EF_t older than this before an observation is stale (the sim's goal is used)
    wait_for_target: false  # lockstep experiments: wait for an EF_t stamped at/after each observation
    target_wait: 0.5        # s (wall clock): longest such wait
