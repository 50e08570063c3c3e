"""
ROS 2 Jazzy adapters around the ROS-free core: the only part of legible_nav importing rclpy.

Executables (``ros2 run legible_nav <name>`` or ``python -m legible_nav.nodes.<name>``):
``planner``, ``simulator``, ``recorder`` and ``viewer``; ``common.run_node`` is the shared
``main`` wrapper.
"""
