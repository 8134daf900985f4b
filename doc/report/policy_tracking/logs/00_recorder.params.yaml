/**:
  ros__parameters:
    output: /tmp/exp8/out/report2/bags/policy_tracking
    poll_period: 0.1
