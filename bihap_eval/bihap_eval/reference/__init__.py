"""Reference goal trajectories for EF_t: :mod:`.waveforms` (rclpy-free core) and the
``reference_generator`` node (:mod:`.reference_generator`)."""
