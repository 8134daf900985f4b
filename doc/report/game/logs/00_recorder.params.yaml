/**:
  ros__parameters:
    output: /work/main/doc/report/bags/game
    poll_period: 0.1
    topics:
    - /bihap/object/pose
    - /bihap/task/goal
    - /bihap/game/score
    - /bihap/end_effect_target
    - /bihap/device/end_effect_target
    - /bihap/feedback/command
    - /bihap/device/torque_sensor
    - /bihap/operator/hand_yaw
    - /clock
