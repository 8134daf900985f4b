# Actuator command, bihap_policy -> bihap_sim, answering one HandObservation.

std_msgs/Header header            # stamp: time the command was computed (s)
uint64 step                       # the HandObservation.step this command answers
float64[] action                  # exactly 20 normalised actuator targets in [-1, 1] (Gymnasium-Robotics ctrl mapping);
                                  # any other length, a NaN or a value outside [-1, 1] is rejected by the sim
