/**:
  ros__parameters:
    output: /work/main/out/report24/bags/policy_tracking
    poll_period: 0.1
