/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /tmp/exp8/out/report/game/device.pty
    use_sim_time: true
