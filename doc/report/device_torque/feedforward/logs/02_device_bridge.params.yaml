/**:
  ros__parameters:
    rendering_mode: 1
    send_config: true
    torque_rate_limit: 1000.0
    url: /work/main/doc/report/device_torque/feedforward/device.pty
