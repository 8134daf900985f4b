# Task state of the error-adaptive feedback rules (paper section III-B).
uint8 UNKNOWN=0     # no valid inputs yet (or inputs stale): no feedback is rendered
uint8 REACHED=1     # |e| < theta_s: target reached, no feedback
uint8 NEAR=2        # theta_s <= |e| < theta_n: near target, no feedback
uint8 FAR=3         # |e| >= theta_n: impedance torque K_e*e + B_e*de/dt
uint8 OVERSHOOT=4   # error crossed zero and grows again: counter-torque
uint8 FAILURE=5     # stalled away from target or object dropped: vibration alert

uint8 state         # one of the constants above
