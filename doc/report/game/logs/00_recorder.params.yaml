/**:
  ros__parameters:
    metadata: '{"bihap.operators": "simulated operators", "bihap.game.plans": "[{\"index\":
      0, \"scene\": \"discrete\", \"subject\": \"A\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 1, \"scene\": \"discrete\", \"subject\": \"A\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 2, \"scene\":
      \"discrete\", \"subject\": \"A\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 3, \"scene\": \"discrete\", \"subject\": \"A\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 4, \"scene\": \"discrete\",
      \"subject\": \"A\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      5, \"scene\": \"discrete\", \"subject\": \"A\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 6, \"scene\": \"discrete\", \"subject\": \"A\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 7, \"scene\":
      \"discrete\", \"subject\": \"A\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 8, \"scene\": \"discrete\", \"subject\": \"A\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 9, \"scene\": \"discrete\",
      \"subject\": \"A\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      10, \"scene\": \"discrete\", \"subject\": \"B\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 11, \"scene\": \"discrete\", \"subject\": \"B\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 12, \"scene\":
      \"discrete\", \"subject\": \"B\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 13, \"scene\": \"discrete\", \"subject\": \"B\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 14, \"scene\": \"discrete\",
      \"subject\": \"B\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      15, \"scene\": \"discrete\", \"subject\": \"B\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 16, \"scene\": \"discrete\", \"subject\": \"B\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 17, \"scene\":
      \"discrete\", \"subject\": \"B\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 18, \"scene\": \"discrete\", \"subject\": \"B\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 19, \"scene\": \"discrete\",
      \"subject\": \"B\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      20, \"scene\": \"discrete\", \"subject\": \"C\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 21, \"scene\": \"discrete\", \"subject\": \"C\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 22, \"scene\":
      \"discrete\", \"subject\": \"C\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 23, \"scene\": \"discrete\", \"subject\": \"C\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 24, \"scene\": \"discrete\",
      \"subject\": \"C\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      25, \"scene\": \"discrete\", \"subject\": \"C\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 26, \"scene\": \"discrete\", \"subject\": \"C\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 27, \"scene\":
      \"discrete\", \"subject\": \"C\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 28, \"scene\": \"discrete\", \"subject\": \"C\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 29, \"scene\": \"discrete\",
      \"subject\": \"C\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      30, \"scene\": \"discrete\", \"subject\": \"D\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 31, \"scene\": \"discrete\", \"subject\": \"D\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 32, \"scene\":
      \"discrete\", \"subject\": \"D\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 33, \"scene\": \"discrete\", \"subject\": \"D\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 34, \"scene\": \"discrete\",
      \"subject\": \"D\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      35, \"scene\": \"discrete\", \"subject\": \"D\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 36, \"scene\": \"discrete\", \"subject\": \"D\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 37, \"scene\":
      \"discrete\", \"subject\": \"D\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 38, \"scene\": \"discrete\", \"subject\": \"D\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 39, \"scene\": \"discrete\",
      \"subject\": \"D\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      40, \"scene\": \"discrete\", \"subject\": \"E\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 41, \"scene\": \"discrete\", \"subject\": \"E\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 42, \"scene\":
      \"discrete\", \"subject\": \"E\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 43, \"scene\": \"discrete\", \"subject\": \"E\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 44, \"scene\": \"discrete\",
      \"subject\": \"E\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      45, \"scene\": \"discrete\", \"subject\": \"E\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 46, \"scene\": \"discrete\", \"subject\": \"E\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 47, \"scene\":
      \"discrete\", \"subject\": \"E\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 48, \"scene\": \"discrete\", \"subject\": \"E\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 49, \"scene\": \"discrete\",
      \"subject\": \"E\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      50, \"scene\": \"continuous\", \"subject\": \"A\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 51, \"scene\": \"continuous\", \"subject\": \"A\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 52, \"scene\":
      \"continuous\", \"subject\": \"A\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 53, \"scene\": \"continuous\", \"subject\": \"A\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 54, \"scene\": \"continuous\",
      \"subject\": \"A\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      55, \"scene\": \"continuous\", \"subject\": \"A\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 56, \"scene\": \"continuous\", \"subject\": \"A\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 57, \"scene\":
      \"continuous\", \"subject\": \"A\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 58, \"scene\": \"continuous\", \"subject\": \"A\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 59, \"scene\": \"continuous\",
      \"subject\": \"A\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      60, \"scene\": \"continuous\", \"subject\": \"B\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 61, \"scene\": \"continuous\", \"subject\": \"B\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 62, \"scene\":
      \"continuous\", \"subject\": \"B\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 63, \"scene\": \"continuous\", \"subject\": \"B\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 64, \"scene\": \"continuous\",
      \"subject\": \"B\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      65, \"scene\": \"continuous\", \"subject\": \"B\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 66, \"scene\": \"continuous\", \"subject\": \"B\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 67, \"scene\":
      \"continuous\", \"subject\": \"B\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 68, \"scene\": \"continuous\", \"subject\": \"B\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 69, \"scene\": \"continuous\",
      \"subject\": \"B\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      70, \"scene\": \"continuous\", \"subject\": \"C\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 71, \"scene\": \"continuous\", \"subject\": \"C\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 72, \"scene\":
      \"continuous\", \"subject\": \"C\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 73, \"scene\": \"continuous\", \"subject\": \"C\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 74, \"scene\": \"continuous\",
      \"subject\": \"C\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      75, \"scene\": \"continuous\", \"subject\": \"C\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 76, \"scene\": \"continuous\", \"subject\": \"C\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 77, \"scene\":
      \"continuous\", \"subject\": \"C\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 78, \"scene\": \"continuous\", \"subject\": \"C\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 79, \"scene\": \"continuous\",
      \"subject\": \"C\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      80, \"scene\": \"continuous\", \"subject\": \"D\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 81, \"scene\": \"continuous\", \"subject\": \"D\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 82, \"scene\":
      \"continuous\", \"subject\": \"D\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 83, \"scene\": \"continuous\", \"subject\": \"D\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 84, \"scene\": \"continuous\",
      \"subject\": \"D\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      85, \"scene\": \"continuous\", \"subject\": \"D\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 86, \"scene\": \"continuous\", \"subject\": \"D\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 87, \"scene\":
      \"continuous\", \"subject\": \"D\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 88, \"scene\": \"continuous\", \"subject\": \"D\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 89, \"scene\": \"continuous\",
      \"subject\": \"D\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}, {\"index\":
      90, \"scene\": \"continuous\", \"subject\": \"E\", \"feedback\": \"on\", \"trial\":
      0, \"seed\": 0}, {\"index\": 91, \"scene\": \"continuous\", \"subject\": \"E\",
      \"feedback\": \"on\", \"trial\": 1, \"seed\": 1}, {\"index\": 92, \"scene\":
      \"continuous\", \"subject\": \"E\", \"feedback\": \"on\", \"trial\": 2, \"seed\":
      2}, {\"index\": 93, \"scene\": \"continuous\", \"subject\": \"E\", \"feedback\":
      \"on\", \"trial\": 3, \"seed\": 3}, {\"index\": 94, \"scene\": \"continuous\",
      \"subject\": \"E\", \"feedback\": \"on\", \"trial\": 4, \"seed\": 4}, {\"index\":
      95, \"scene\": \"continuous\", \"subject\": \"E\", \"feedback\": \"off\", \"trial\":
      0, \"seed\": 0}, {\"index\": 96, \"scene\": \"continuous\", \"subject\": \"E\",
      \"feedback\": \"off\", \"trial\": 1, \"seed\": 1}, {\"index\": 97, \"scene\":
      \"continuous\", \"subject\": \"E\", \"feedback\": \"off\", \"trial\": 2, \"seed\":
      2}, {\"index\": 98, \"scene\": \"continuous\", \"subject\": \"E\", \"feedback\":
      \"off\", \"trial\": 3, \"seed\": 3}, {\"index\": 99, \"scene\": \"continuous\",
      \"subject\": \"E\", \"feedback\": \"off\", \"trial\": 4, \"seed\": 4}]", "bihap.game.config":
      "{\"trial_duration\": 30.0, \"warmup\": null}"}'
    output: /work/main/out/report24c/bags/game
    poll_period: 0.1
    topics:
    - /bihap/object/pose
    - /bihap/task/goal
    - /bihap/game/score
    - /bihap/end_effect_target
    - /bihap/device/end_effect_target
    - /bihap/feedback/command
    - /bihap/device/torque_sensor
    - /bihap/operator/hand_yaw
    - /clock
