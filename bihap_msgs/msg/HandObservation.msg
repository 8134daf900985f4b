# One atomic simulator step, bihap_sim -> bihap_policy (25 Hz: dt = 0.04 s).
# The policy rebuilds its 68-value input from exactly these fields
# (Gymnasium-Robotics order: qpos 24, qvel 24, object qvel 6, object pose 7, goal 7).
# Joint names (same order) are on /bihap/hand/joint_states.

std_msgs/Header header            # stamp: simulation time of this state (s); frame_id: "world"
uint64 step                       # control steps since the last reset (0 = the reset state)
uint32 episode                    # number of resets since start
float64[24] joint_position        # hand joint angles (rad)
float64[24] joint_velocity        # hand joint velocities (rad/s)
float64[3] object_position        # cube centre in the world frame (m)
float64[4] object_orientation     # cube orientation quaternion, ROS order (x, y, z, w)
float64[3] object_linear_velocity # cube linear velocity, as MuJoCo's free-joint qvel (m/s)
float64[3] object_angular_velocity # cube angular velocity, as MuJoCo's free-joint qvel (rad/s)
float64[3] goal_position          # goal cube position used by the sim (m)
float64[4] goal_orientation       # goal orientation the sim currently holds, (x, y, z, w)
float64 object_yaw                # unwrapped cube yaw about world z (rad, CCW positive)
bool object_dropped               # the cube fell below the palm (episode failed)
