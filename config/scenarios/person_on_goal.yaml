# A person stands on the robot's goal and stays: there is no way to reach it.
name: person_on_goal
description: a person stands on the robot's goal
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [10.0, 0.0, 3.141592653589793, 0.0], goal: [10.0, 0.0]}
