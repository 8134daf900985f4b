/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/w16/out/report21/game/device.pty
    use_sim_time: true
