# Parameters of bihap_eval/game for `ros2 launch bihap_eval game.launch.py` (full ROS installs).
# Only the commonly tuned ones; every other parameter keeps the node's default
# (`ros2 param describe /game <name>` lists them with units). Units: SI (s, rad, Hz).
# Defaults and why: see bihap_eval/bihap_eval/game/rules.py (module docstring).
game:
  ros__parameters:
    scene: discrete           # discrete (jumping targets) | continuous (moving target)
    trial: 0                  # trial index, reported in GameScore.trial
    seed: 0                   # seeds the target schedule (same seed: same targets)
    trial_duration: 60.0      # s scored (1500 steps at 25 Hz)
    warmup: 2.0               # s before scoring, goal at the start goal
    theta_s: 0.028            # rad: WHITE region (paper)
    theta_n: 0.056            # rad: BLUE region (paper)
    # fit_tolerance: the default is exactly radians(1.6), one point per step inside (Eq. 10)
    hold_time: 1.6            # s held inside the fit band completes a target
    trigger: pose             # pose: one step per /bihap/object/pose (lockstep); timer: at `rate`
    exit_on_finish: false     # true: exit 0 after the final score (experiment runners)
