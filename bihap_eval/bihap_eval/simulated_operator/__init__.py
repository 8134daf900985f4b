"""A simulated operator holding the device: :mod:`.model` (rclpy-free, documented model) and
the ``simulated_operator`` node (:mod:`.simulated_operator`)."""
