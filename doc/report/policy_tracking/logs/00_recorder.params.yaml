/**:
  ros__parameters:
    output: /work/main/doc/report/bags/policy_tracking
    poll_period: 0.1
