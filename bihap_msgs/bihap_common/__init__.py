"""Shared helpers of the Bi-Hap nodes (installed by the ``bihap_msgs`` package).

Modules:

- :mod:`bihap_common.params`: a node's parameter table (:class:`~bihap_common.params.Param`),
  declaring it with descriptors and ranges, and the one rule for bad parameters (one line on
  stderr, exit code 2).
- :mod:`bihap_common.node_main`: :func:`~bihap_common.node_main.run_node`, the one ``main`` of
  every node (init, construct, spin, clean stop on SIGINT/SIGTERM, exit codes 0/1/2).
- :mod:`bihap_common.diagnostics`: :class:`~bihap_common.diagnostics.DiagnosticsPublisher`
  for ``/diagnostics``.
- :mod:`bihap_common.angles`: yaw <-> quaternion and angle wrapping (pure Python).
- :mod:`bihap_common.stamps`: message stamps as integer nanoseconds or float seconds.
- :mod:`bihap_common.param_change`: run-time parameter changes checked against a node's pure
  configuration function (rclpy-free).

Only :mod:`bihap_common.angles`, :mod:`bihap_common.param_change` and the rclpy-free half of
:mod:`bihap_common.params` can be imported without ROS; rclpy is imported where it is needed.
"""
