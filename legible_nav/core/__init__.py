"""The planner core: types, parameters, dynamics, QPs, SCP, IBR, safety, the facade (no ROS)."""
