/**:
  ros__parameters:
    clock: lockstep
    pty_link: /tmp/exp10/out/report4/game/device.pty
    seed: 0
    transport: pty
    use_sim_time: true
