# State of the haptic cube device as seen by the bridge (100 Hz).

std_msgs/Header header            # stamp: host receive time (s)
bool connected                    # link to the device is up
uint8 MODE_VELOCITY_PID=0         # the paper's mode: torque -> speed target -> velocity PID on phase voltage
uint8 MODE_FEEDFORWARD=1          # model-based feedforward voltage + PID correction
uint8 rendering_mode              # one of MODE_*
float64 flywheel_speed            # measured flywheel speed (rad/s)
float64 flywheel_speed_target     # flywheel speed target of the firmware loop (rad/s)
float64 phase_voltage             # q-axis phase voltage command Uq (V)
float64 torque_command            # torque last forwarded to the device (N·m)
float64 torque_estimate           # device estimate of the reaction torque -J*dw/dt (N·m)
float64 battery_voltage           # V
uint32 faults                     # device fault bitmask (see bihap_device README)
uint32 watchdog_trips             # device command-watchdog trips since boot
uint64 frames_received            # valid frames decoded by the host
uint64 frames_corrupt             # frames dropped by the host decoder (CRC, framing, length)
uint64 commands_sent              # command frames sent to the device
uint64 commands_rejected          # feedback commands rejected by host-side limits (NaN, ...)
uint32 reconnects                 # successful reconnections since start
