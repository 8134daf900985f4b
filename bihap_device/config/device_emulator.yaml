# Parameters of bihap_device/device_emulator for `ros2 launch bihap_device device_emulator.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /device_emulator <name>` lists them with units). Units: SI.
device_emulator:
  ros__parameters:
    transport: pty            # pty | tcp
    pty_link: /tmp/bihap_device  # symlink to the pty; the bridge's default url
    tcp_host: 127.0.0.1
    tcp_port: 5760
    device_id: bihap-emulator # answered in the handshake
    key_file: ""              # shared key (chmod 600); "" = no key (pty, or loopback TCP only)
    clock: realtime
    seed: 0
    torque_sensor: true       # 500 Hz torque-sensor samples (test rig)
    imu_fused: true           # on-board orientation fusion like the GY-95T
    plant: default            # default (assumed 2804 gimbal motor) | paper (fitted to the paper's Tables IV/V)
    link_delay: 0.0           # one-way host -> device delay, s (0: a wire; the paper's Wi-Fi: see bihap_device/README.md)
    link_jitter: 0.0          # mean exponential extra delay, s (in order)
