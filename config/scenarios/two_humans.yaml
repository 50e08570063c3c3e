# Two interacting humans: one nearly head-on (0.3 m off the robot's line), one crossing
# from the robot's right toward the point the robot reaches after about 4 s.
name: two_humans
description: one oncoming and one crossing human
duration: 7.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [10.0, 0.3, 3.141592653589793, 0.0], goal: [0.0, 0.3]}
  - {start: [6.0, -5.0, 1.5707963267948966, 0.0], goal: [6.0, 5.0]}
