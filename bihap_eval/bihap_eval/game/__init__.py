"""The telemanipulation game: :mod:`.rules` (rclpy-free core: targets, fit count, scoring)
and the ``game`` node (:mod:`.game`)."""
