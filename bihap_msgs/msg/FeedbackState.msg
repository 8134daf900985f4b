# Internal state of the error-adaptive feedback strategy, for evaluation and plots.

std_msgs/Header header            # stamp: time of the update (s)
TaskState task_state              # current task state
float64 goal_yaw                  # goal yaw about z (rad, unwrapped)
float64 object_yaw                # object yaw about z (rad, unwrapped)
float64 error                     # wrapped yaw(goal) - yaw(object) (rad, in [-pi, pi))
float64 error_rate                # filtered d(error)/dt (rad/s)
float64 workload                  # workload estimate l_t in (0, 1) (unitless)
float64 theta_s                   # success threshold in force (rad)
float64 theta_n                   # near-target threshold in force (rad)
float64 stiffness                 # K_e in force (N·m/rad)
float64 damping                   # B_e in force (N·m·s/rad)
float64 torque_unlimited          # torque before device scaling/saturation (N·m)
float64 torque                    # torque sent (N·m), after scaling, saturation and momentum washout
float64 vibration_amplitude       # 0..1
float64 vibration_frequency       # Hz
bool inputs_valid                 # false when an input is stale or non-finite (output forced to zero)
