# Parameters of bihap_eval/operator_station for `ros2 launch bihap_eval operator_station.launch.py`
# (full ROS installs). Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /operator_station <name>` lists them with units). Units: SI (s, rad, Hz).
# What the station does: bihap_eval/bihap_eval/station/operator_station.py (module docstring) and the README.
operator_station:
  ros__parameters:
    host: 127.0.0.1           # loopback only; another address needs allow_remote: true
    port: 8765                # http://127.0.0.1:8765/
    allow_remote: false
    display_rate: 30.0        # Hz: state pushes to each page
    target_rate: 50.0         # Hz: EF_t re-sent while the page is the operator's device
    input_rate_limit: 100.0   # Hz: page inputs accepted on average (burst: input_burst)
    yaw_limit: 1.5707963267948966   # rad: |EF_t| a page may ask for
    device_present: false     # true: a device is the EF_t source (the page only displays)
    hand_topic: ''            # with the emulated device: /bihap/operator/hand_yaw (the page turns it)
    subject: S01              # study defaults (the page can change them)
    condition: 'on'           # feedback on | off
    scene: discrete           # discrete | continuous
    trials: 5
    trial_duration: 60.0      # s scored per trial
    warmup: 2.0               # s before scoring
    countdown: 3.0            # s before each trial
    seed: 0                   # trial k has game seed seed + k - 1 (on and off see the same targets)
    study_dir: out/station    # trial bags: <study_dir>/<subject>/<subject>_<scene>_fb-<cond>_t<k>_<date>/
