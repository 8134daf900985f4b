# Parameters of bihap_eval/recorder for `ros2 launch bihap_eval recorder.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /recorder <name>` lists them with units). Units: SI.
recorder:
  ros__parameters:
    output: ""                # bag directory to create; "": bihap_<date>-<time> in the working dir
    topics: ["/bihap/**", "/diagnostics", "/clock"]
    flush_period: 0.5         # s: bounds the data lost on a crash
