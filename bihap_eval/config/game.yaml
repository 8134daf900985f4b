# Parameters of bihap_eval/game for `ros2 launch bihap_eval game.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /game <name>` lists them with units). Units: SI.
game:
  ros__parameters:
    # TODO(bihap_eval game): draft names inferred from DESIGN.md; align with game_node.py
    scene: discrete           # discrete (jumping targets) | continuous (moving targets)
    trial_duration: 60.0      # s
