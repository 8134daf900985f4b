/**:
  ros__parameters:
    output: /work/main/out/report23/bags/policy_tracking
    poll_period: 0.1
