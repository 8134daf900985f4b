/**:
  ros__parameters:
    output: /tmp/w16/out/report21/bags/policy_tracking
    poll_period: 0.1
