/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/rep15/out/report17/game/device.pty
    use_sim_time: true
