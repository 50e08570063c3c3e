# A detour: a 2 m x 2 m block on the straight line from the robot to its goal, a route
# around its lower side (0.9 m from its corners, 1 m from its face), and a person crossing
# the detour from the lower right towards the upper left, below the block: with no
# avoidance the two would meet where the route turns down, about (3.4, -1.8).
name: detour
description: a block on the straight line, a route around it, a person crossing
duration: 16.0
goal_tolerance: 0.3
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [9.5, -5.0, 2.6546934218, 0.0], goal: [1.0, -0.5]}
obstacles:
  - {polygon: [[4.0, -1.0], [6.0, -1.0], [6.0, 1.0], [4.0, 1.0]]}
route: [[0.0, 0.0], [2.5, 0.0], [3.5, -2.0], [6.5, -2.0], [7.5, 0.0], [10.0, 0.0]]
