/**:
  ros__parameters:
    initial_yaw: 0.0
    lockstep_timeout: 30.0
    max_steps: 0
    mode: lockstep
    reset_on_drop: false
    seed: 0
    wait_for_commander: true
