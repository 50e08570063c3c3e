# A person stands still 3 m ahead in the robot's path, at their goal, and does not make
# room; there is free space on both sides. A safe robot goes round (and does not stop short).
name: person_standing
description: a person stands still 3 m ahead in the robot's path
duration: 15.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [3.0, 0.0, 0.0, 0.0], goal: [3.0, 0.0]}
