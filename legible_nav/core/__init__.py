"""
The planner core, ROS-free (numpy, scipy, osqp), in data-flow order.

datatypes, params (the parameter schema), planar, dynamics, inconvenience, qp_layout, qp,
osqp_session, prediction, conditioning, scp, deadline, ibr, safety, planner (the facade).
"""
