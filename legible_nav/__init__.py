"""
legible_nav: legible and proactive robot planning among people (ROS-free core).

Geldenbott & Leung, "Legible and Proactive Robot Planning for Prosocial Human-Robot
Interactions", ICRA 2024. Nothing in this package outside ``legible_nav.nodes`` imports rclpy.
"""

__version__ = '0.1.0'
