# Parameters of bihap_eval/simulated_operator for `ros2 launch bihap_eval simulated_operator.launch.py`
# (full ROS installs). Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /simulated_operator <name>` lists them with units). Units: SI.
# The model and the five subjects: bihap_eval/bihap_eval/simulated_operator/model.py. Results obtained with it come
# from a SIMULATED operator, not from people.
simulated_operator:
  ros__parameters:
    subject: A                # simulated subject A-E
    seed: 0                   # seeds the operator's visual and motor noise
    feedback_enabled: true    # false: the device without feedback (no torque, no vibration felt)
    clock: realtime           # realtime: timer at `rate`; lockstep: one model step per /clock
    rate: 100.0               # Hz (clock=realtime)
    torque_source: sensor     # sensor: /bihap/device/torque_sensor; command: /bihap/feedback/command
    # Overrides of the subject's parameters (NaN = the subject's value), e.g.:
    # visual_delay: 0.2       # s
    # haptic_delay: 0.07      # s
