/**:
  ros__parameters:
    lockstep_timeout: 30.0
    max_steps: 0
    mode: lockstep
    reset_on_drop: false
    seed: 2000000
    wait_for_commander: true
