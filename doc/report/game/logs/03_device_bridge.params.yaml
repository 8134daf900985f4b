/**:
  ros__parameters:
    command_timeout: 5.0
    link_timeout: 5.0
    url: /work/main/out/report24c/game/device.pty
    use_sim_time: true
