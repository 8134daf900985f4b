"""Reference goal trajectories for EF_t: :mod:`.waveforms` (rclpy-free core), :mod:`.params`
(the node's parameter table and pure config function, rclpy-free) and the
``reference_generator`` node (:mod:`.reference_generator`)."""
