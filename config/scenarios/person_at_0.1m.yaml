# A person appears 0.1 m ahead of the robot's centre (the sensors' worst case) and stays.
name: person_at_0.1m
description: a person stands 0.1 m ahead of the robot's centre
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [0.1, 0.0, 0.0, 0.0], goal: [0.1, 0.0]}
