"""A simulated operator holding the device: :mod:`.model` (rclpy-free, documented model),
:mod:`.params` (the node's parameter table and pure config function, rclpy-free) and the
``simulated_operator`` node (:mod:`.simulated_operator`)."""
