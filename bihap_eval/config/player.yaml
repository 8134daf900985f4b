# Parameters of bihap_eval/player for `ros2 launch bihap_eval player.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /player <name>` lists them with units). Units: SI.
player:
  ros__parameters:
    bag: ""                   # bag directory to play (set it: bag:=PATH)
    rate: 1.0                 # playback speed factor
    loop: false
    clock: none               # none | bag | playback
