/**:
  ros__parameters:
    clock: realtime
    imu_fused: true
    pty_link: /work/main/doc/report/device_torque/velocity_pid/device.pty
    rendering_mode: 0
    seed: 0
    torque_sensor: true
    transport: pty
