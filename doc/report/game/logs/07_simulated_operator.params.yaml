/**:
  ros__parameters:
    clock: lockstep
    initial_yaw: 0.0
    seed: 0
    subject: A
    use_sim_time: true
