# A box, a pillar and a thin wall beside a route; one person coming the other way. For the
# simulator's scan, costmap and plan (test_simulator_node, test_recorder, test_viewer).
name: obstacle_room
description: a box, a pillar and a thin wall beside the robot's route, one person ahead
duration: 5.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [8.0, 0.0]}
humans:
  - {start: [6.0, 0.3, 3.141592653589793, 0.0], goal: [0.0, 0.3]}
obstacles:
  - {polygon: [[3.0, 1.0], [5.0, 1.0], [5.0, 2.0], [3.0, 2.0]]}
  - {circle: {center: [4.0, -1.5], radius: 0.4}}
  - {polygon: [[-1.0, -3.0], [9.0, -3.0]]}
route: [[0.0, 0.0], [2.0, -0.5], [6.0, -0.5], [8.0, 0.0]]
