# Parameters of bihap_device/device_bridge for `ros2 launch bihap_device device_bridge.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /device_bridge <name>` lists them with units). Units: SI.
device_bridge:
  ros__parameters:
    url: /tmp/bihap_device    # /dev/ttyUSB0, socket://HOST:PORT (Wi-Fi TCP), or the emulator's pty link
    device_id: ""             # the device's handshake id to insist on; "" = any Bi-Hap device
    key_file: ""              # shared key (chmod 600) for an authenticated link; required for Wi-Fi TCP in practice
    baudrate: 921600          # real UARTs only
    torque_limit: 0.05        # N*m: host-side limit of forwarded torque commands
    rendering_mode: 0         # 0: velocity PID (paper), 1: feed-forward + PID correction
    pid_gains_velocity_pid: [0.2, 20.0, 0.0]  # paper: K_p, K_i, K_d
    state_rate: 100.0         # Hz: the most /bihap/device/state per second (on device reports)
