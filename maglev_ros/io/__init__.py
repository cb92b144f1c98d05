"""File and wire formats: topic contract, CDR codec, MCAP recording, rerun view (no rclpy)."""
