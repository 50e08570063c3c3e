# Two streams crossing the robot's path: four people walking north across it at x = 6
# (ORCA) and four walking south-west across it (three with social forces, one IBR human):
# a mixed crowd.
name: crossing_streams
description: two streams of people crossing the robot's path, mixed models
duration: 14.0
goal_tolerance: 0.3
robot:
  start: [0.0, 0.0, 0.0, 0.0]
  goal: [12.0, 0.0]
humans:
- start: [5.4, -4.0, 1.5708, 0.0]
  goal: [5.4, 10.0]
  model: orca
- start: [6.6, -5.8, 1.5708, 0.0]
  goal: [6.6, 8.2]
  model: orca
- start: [5.4, -7.6, 1.5708, 0.0]
  goal: [5.4, 6.4]
  model: orca
- start: [6.6, -9.4, 1.5708, 0.0]
  goal: [6.6, 4.6]
  model: orca
- start: [9.0, 6.0, -2.1588, 0.0]
  goal: [1.0, -6.0]
  model: sfm
- start: [8.5, 7.8, -2.1588, 0.0]
  goal: [0.5, -4.2]
  model: sfm
- start: [8.0, 9.6, -2.1588, 0.0]
  goal: [0.0, -2.4]
  model: ibr
- start: [7.5, 11.4, -2.1588, 0.0]
  goal: [-0.5, -0.6]
  model: sfm
