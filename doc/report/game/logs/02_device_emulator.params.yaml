/**:
  ros__parameters:
    clock: lockstep
    pty_link: /tmp/ci12/out/report6/game/device.pty
    seed: 0
    torque_sensor_rate: 25.0
    transport: pty
    use_sim_time: true
