/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/exp10/out/report4/game/device.pty
    use_sim_time: true
