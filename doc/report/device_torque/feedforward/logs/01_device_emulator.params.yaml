/**:
  ros__parameters:
    clock: realtime
    imu_fused: true
    link_delay: 0.00760216674471063
    link_jitter: 0.00253405558157021
    plant: paper
    pty_link: /work/main/out/report25c/device_torque/feedforward/device.pty
    rendering_mode: 1
    seed: 1
    torque_sensor: true
    transport: pty
