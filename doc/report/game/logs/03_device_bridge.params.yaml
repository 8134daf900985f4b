/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/ci15b/out/report19/game/device.pty
    use_sim_time: true
