/**:
  ros__parameters:
    clock: lockstep
    imu_rate: 25.0
    pty_link: /work/main/out/report24c/game/device.pty
    seed: 0
    torque_sensor_rate: 25.0
    transport: pty
    use_sim_time: true
