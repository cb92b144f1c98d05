"""File and wire formats: topics, CDR, MCAP recording, rerun view (no rclpy)."""  # noqa: A005
# A005: the package is maglev_ros.io, only ever imported by its absolute name.
