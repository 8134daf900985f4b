/**:
  ros__parameters:
    control_period: 0.04
    lead_periods: 1
    rate: 25.0
    time_base: step
    use_sim_time: true
