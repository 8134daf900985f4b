"""The paper's experiments, one module (or, for the game, one subpackage) per experiment,
each holding its in-process and over-graph variants; :mod:`.cli` is ``./bihap experiment``.

- :mod:`.policy_tracking`: Tables I and II;
- :mod:`.device_torque`: Tables IV and V;
- :mod:`.game`: Table III and the mixed-effects model.
"""
