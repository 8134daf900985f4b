/**:
  ros__parameters:
    clock: lockstep
    pty_link: /work/main/doc/report/game/device.pty
    seed: 0
    transport: pty
    use_sim_time: true
