"""The model: continuous and sampled-data dynamics, critical speeds, figures (no rclpy)."""
