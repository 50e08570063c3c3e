# A doorway: a thin wall across the room at x = 5 with a 1.8 m door (y in [-0.9, 0.9]).
# A 0.5 m body through the door has 0.8 m to spare, and two bodies need 1 m between centres:
# only one fits through at a time. The person comes through from the far side (it starts
# nearer the door) towards a goal up and to the left; the robot's route (what a global
# planner gives) runs through the door's middle.
name: doorway
description: a person comes through a 1.8 m door the robot is heading for
duration: 16.0
goal_tolerance: 0.3
robot: {start: [0.0, -1.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [8.0, -0.3, 3.141592653589793, 0.0], goal: [1.0, 1.5]}
obstacles:
  - {polygon: [[5.0, 0.9], [5.0, 6.0]]}
  - {polygon: [[5.0, -0.9], [5.0, -6.0]]}
route: [[0.0, -1.0], [3.5, 0.0], [6.5, 0.0], [10.0, 0.0]]
