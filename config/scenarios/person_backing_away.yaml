# A person 2 m ahead walks away from the robot, slower than it, along its path.
name: person_backing_away
description: a person 2 m ahead walks away along the robot's path at 0.5 m/s
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [2.0, 0.0, 0.0, 0.5], goal: [20.0, 0.0]}
