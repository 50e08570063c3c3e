# A person walks straight at the robot at 1 m/s along its path, toward a goal behind it.
name: person_pursuing
description: a person walks straight at the robot at 1 m/s
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [6.0, 0.0, 3.141592653589793, 1.0], goal: [-6.0, 0.0]}
