# Parameters of bihap_eval/reference_generator for `ros2 launch bihap_eval reference_generator.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /reference_generator <name>` lists them with units). Units: SI.
reference_generator:
  ros__parameters:
    waveform: sine            # sine | square | constant | step
    amplitude: 0.25           # rad: A
    omega: 0.1                # rad per time unit: ω
    time_base: step           # step: ω per control step (dt below) | second: ω in rad/s
    control_period: 0.04      # s: the simulator's control step
    phase: 0.0                # rad
    offset: 0.0               # rad
    rate: 25.0                # Hz (node clock; sim time with use_sim_time)
    frame_id: world
    time_origin: -1.0         # s on the node clock of t = 0; < 0: first tick
