/**:
  ros__parameters:
    clock: lockstep
    pty_link: /tmp/exp8/out/report/game/device.pty
    seed: 0
    transport: pty
    use_sim_time: true
