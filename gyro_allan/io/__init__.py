"""Input and output: sample files, bags and the serial protocol (no numerics, no rclpy)."""
