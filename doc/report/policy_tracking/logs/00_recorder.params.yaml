/**:
  ros__parameters:
    output: /work/main/out/report24b/bags/policy_tracking
    poll_period: 0.1
