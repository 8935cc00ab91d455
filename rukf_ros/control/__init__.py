"""Reference trajectory and the PD + friction-compensation law (numpy only, no rclpy)."""
