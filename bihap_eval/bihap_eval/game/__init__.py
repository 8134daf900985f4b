"""The telemanipulation game: :mod:`.rules` (rclpy-free core: targets, fit count, scoring),
:mod:`.params` (the node's parameter table and pure config function, rclpy-free) and the
``game`` node (:mod:`.game`)."""
