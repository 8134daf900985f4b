"""The operator station: the paper's game screen (Fig. 5b) in a browser, served by a ROS node.

- :mod:`bihap_eval.station.core`: rclpy-free core (message validation, state -> page
  JSON, rate limiting, controller arbitration, the study's trial sequence);
- :mod:`bihap_eval.station.server`: the aiohttp HTTP + WebSocket server, in its own
  thread and asyncio event loop (rclpy-free);
- :mod:`bihap_eval.station.params`: the node's parameter table and its pure config function
  (rclpy-free);
- :mod:`bihap_eval.station.operator_station`: the ROS 2 node ``operator_station`` (executable of
  ``bihap_eval``) that ties both to the game's topics;
- :mod:`bihap_eval.station.client`: a WebSocket client of the station (tests, benchmark,
  scripted studies; rclpy-free);
- :mod:`bihap_eval.station.cli`: ``./bihap station`` (the whole graph, one command).

The page itself (plain HTML/JS/CSS, no build step) is ``bihap_eval/station/`` in the
source tree, installed to ``share/bihap_eval/station/``.
"""
