"""Testbed logic the nodes run: aero, sensor, controller, run summary (no rclpy)."""
