/**:
  ros__parameters:
    rendering_mode: 0
    send_config: true
    speed_limit: 250.0
    state_rate: 100.0
    torque_rate_limit: 1000.0
    url: /work/main/out/report25c/device_torque/velocity_pid/device.pty
    voltage_limit: 12.0
    washout_deadband: 250.0
