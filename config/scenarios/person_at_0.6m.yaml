# A person appears 0.6 m ahead of the robot, inside the 1 m collision radius, and stays.
name: person_at_0.6m
description: a person stands 0.6 m ahead, already inside the collision radius
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [0.6, 0.0, 0.0, 0.0], goal: [0.6, 0.0]}
