"""Recording: rosbag2 write/read/recover, metrics from a bag, soak reports (no rclpy)."""
