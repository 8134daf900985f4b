# Parameters of bihap_feedback/feedback_node for `ros2 launch bihap_feedback feedback_node.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /feedback_node <name>` lists them with units). Units: SI.
feedback_node:
  ros__parameters:
    rate_hz: 25.0             # Hz: control rate of the feedback timer (node clock)
    input_timeout: 0.2        # s: inputs older than this are stale -> zero output
    stiffness: 2.5            # N*m/rad: K_e (paper)
    damping: 1.0              # N*m*s/rad: B_e (paper)
    theta_s: 0.028            # rad: success threshold (paper)
    theta_n: 0.056            # rad: near-target threshold (paper)
    torque_limit: 0.03        # N*m: device torque limit
    vibration_frequency: 200.0  # Hz: vibrotactile carrier (Pacinian range)
