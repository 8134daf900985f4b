/**:
  ros__parameters:
    output: /work/main/out/report25c/bags/device_torque_velocity_pid
    poll_period: 0.1
    topics:
    - /bihap/feedback/command
    - /bihap/device/torque_sensor
    - /bihap/device/state
    - /diagnostics
