/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/ci14e/out/report16/game/device.pty
    use_sim_time: true
