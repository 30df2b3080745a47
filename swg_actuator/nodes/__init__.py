"""rclpy nodes: thin wiring of the core to parameters and topics."""
