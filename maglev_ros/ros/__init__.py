"""rclpy adapters: QoS profiles, parameter declaration, and the nodes."""
