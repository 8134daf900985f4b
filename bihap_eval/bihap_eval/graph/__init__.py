"""Running node executables as one ROS graph (experiments, the demo, the station, tests/).

``processes`` (rclpy-free: domain leases, params files, executables, supervised node
processes, :class:`~bihap_eval.graph.processes.Graph`), ``client`` (the rclpy client node),
``runner`` (the experiments' entry point: re-exports both, plus ``Progress``). The test
harness ``tests/harness.py`` is a thin pytest layer over ``processes`` and ``client``.
"""
