# Haptic command, bihap_feedback -> bihap_device (bridge), 25-200 Hz.
# Always bounded: |torque| <= the node's device torque limit, amplitude in [0, 1].

std_msgs/Header header            # stamp: time of the feedback decision (s)
float64 torque                    # torque to render about the device z axis (N·m, CCW positive)
float64 vibration_amplitude       # vibrotactile intensity, 0 (off) .. 1 (full scale)
float64 vibration_frequency       # vibration carrier frequency (Hz); 0 when off
TaskState task_state              # the state that produced this command
