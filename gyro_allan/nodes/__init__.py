"""ROS 2 nodes: thin adapters from parameters and topics to the core (the only modules importing rclpy)."""
