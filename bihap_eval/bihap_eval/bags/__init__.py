"""rosbag2 (v9, MCAP) bags: writing, reading, re-indexing, replay, signal extraction.

- :mod:`.storage`: :class:`BagWriter` / :class:`BagReader`, ``reindex`` (rclpy-free);
- :mod:`.message_types`: message definitions from the installed interface files (rclpy-free);
- :mod:`.signals`: the evaluation signals of a bag (goal, object, EF_t, torque), rclpy-free;
- :mod:`.playback`: replay timing (rclpy-free core of the ``player`` node);
- :mod:`.params`: the two nodes' parameter tables and pure config functions (rclpy-free);
- :mod:`.ros_io`: the rclpy helpers the two nodes share (message classes, QoS, stop signals,
  ``run_bag_node``: their ``main``);
- :mod:`.recorder`, :mod:`.player`: the ``recorder`` and ``player`` nodes;
- :mod:`.record_cli`, :mod:`.play_cli`, :mod:`.metrics_cli`: ``./bihap record|play|metrics``.
"""
