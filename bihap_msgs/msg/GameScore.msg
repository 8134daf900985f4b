# Telemanipulation game score (paper Eq. 10), published every control step.

std_msgs/Header header            # stamp (s)
string scene                      # "discrete" or "continuous"
uint32 trial                      # trial index
uint8 REGION_WHITE=0              # |e| < theta_s
uint8 REGION_BLUE=1               # theta_s <= |e| < theta_n
uint8 REGION_GREEN=2              # |e| >= theta_n
uint8 region                      # region of the current error
float64 error                     # goal yaw - object yaw (rad)
uint32 fit_count                  # control steps so far with |e| within the fit tolerance
uint32 targets_completed          # targets held within tolerance for the hold time
float64 elapsed                   # trial time so far (s)
bool finished                     # the trial is over
