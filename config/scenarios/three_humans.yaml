# Three interacting humans: an oncoming pair walking side by side 1.6 m apart (the robot's
# line runs between them) and one crossing from the left, plus one peripheral agent that
# walks away ahead of the robot at constant velocity.
name: three_humans
description: oncoming pair, a crossing human and a peripheral walker
duration: 7.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [10.0, 0.8, 3.141592653589793, 0.0], goal: [0.0, 0.8]}
  - {start: [10.0, -0.8, 3.141592653589793, 0.0], goal: [0.0, -0.8]}
  - {start: [4.0, 5.0, -1.5707963267948966, 0.0], goal: [4.0, -5.0]}
peripheral:
  - {start: [2.0, -2.5, 0.0, 0.8]}
