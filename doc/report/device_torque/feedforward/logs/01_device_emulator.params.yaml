/**:
  ros__parameters:
    clock: realtime
    imu_fused: true
    pty_link: /work/main/doc/report/device_torque/feedforward/device.pty
    rendering_mode: 1
    seed: 1
    torque_sensor: true
    transport: pty
