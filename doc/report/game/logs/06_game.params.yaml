/**:
  ros__parameters:
    seed: 0
    trial: 2147483647
    trigger: pose
    use_sim_time: true
    warmup: 3600.0
