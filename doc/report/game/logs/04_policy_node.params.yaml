/**:
  ros__parameters:
    checkpoint: /work/main/bihap_policy/bihap_policy/data/rotate_z/policy.pt
    target_timeout: 0.5
    target_wait: 10.0
    torch_threads: 1
    use_sim_time: true
    wait_for_target: true
