"""The request-planning service the ROS node, bag replay and batch runs share (no rclpy)."""
