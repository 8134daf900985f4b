# Parameters of bihap_sim/sim_node for `ros2 launch bihap_sim sim_node.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /sim_node <name>` lists them with units). Units: SI.
sim_node:
  ros__parameters:
    mode: lockstep            # lockstep (experiments, bags, tests) | realtime (live device)
    seed: 0                   # seed of the first reset (later resets: seed+1, ...)
    lockstep_timeout: 1.0     # s: wait this long for the command answering a step
    reset_on_drop: false      # reset when the cube falls off the palm
    wait_for_commander: true  # lockstep: first observation only once a commander is matched
