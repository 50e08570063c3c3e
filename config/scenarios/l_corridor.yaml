# An L-shaped corridor 3 m wide: along +x (y in [-1.5, 1.5]) to x = 9.5, then up along +y
# (x in [6.5, 9.5]); the inner corner is at (6.5, 1.5). The robot follows the corridor's
# middle round the corner; the person comes down the other leg, out of sight behind the
# corner, towards the robot's start. With 0.5 m bodies the centres keep 1 m from the walls
# (|y| <= 1 in the first leg): passing takes both to keep to a side.
name: l_corridor
description: an L-shaped corridor with a person coming round the corner
duration: 20.0
goal_tolerance: 0.3
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [8.0, 8.0, 1.5707963267948966]}
humans:
  - {start: [8.0, 7.0, -1.5707963267948966, 0.0], goal: [0.5, 0.0]}
obstacles:
  - {polygon: [[-1.0, -1.5], [9.5, -1.5]]}        # outer wall
  - {polygon: [[9.5, -1.5], [9.5, 10.0]]}
  - {polygon: [[-1.0, 1.5], [6.5, 1.5]]}          # inner wall
  - {polygon: [[6.5, 1.5], [6.5, 10.0]]}
route: [[0.0, 0.0], [8.0, 0.0], [8.0, 8.0]]
