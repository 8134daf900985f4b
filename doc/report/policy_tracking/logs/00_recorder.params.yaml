/**:
  ros__parameters:
    output: /tmp/exp10/out/report3/bags/policy_tracking
    poll_period: 0.1
