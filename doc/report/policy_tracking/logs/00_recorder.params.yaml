/**:
  ros__parameters:
    output: /tmp/rep15/out/report17/bags/policy_tracking
    poll_period: 0.1
