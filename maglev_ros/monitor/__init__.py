"""The monitor: online eigenvalue estimation, prediction and flags (no rclpy)."""
