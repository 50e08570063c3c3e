# A group of three walking together (social forces with the group's attraction) toward
# the robot, side by side 0.8 m apart, to goals side by side behind the robot's start.
name: group_of_three
description: the robot meets a group of three walking together
duration: 12.0
goal_tolerance: 0.3
robot:
  start: [0.0, 0.0, 0.0, 0.0]
  goal: [12.0, 0.0]
humans:
- start: [12.0, -0.8, 3.1416, 0.0]
  goal: [-2.0, -0.8]
  model: sfm
  group: friends
- start: [12.0, 0.0, 3.1416, 0.0]
  goal: [-2.0, 0.0]
  model: sfm
  group: friends
- start: [12.0, 0.8, 3.1416, 0.0]
  goal: [-2.0, 0.8]
  model: sfm
  group: friends
