# Bidirectional flow in a 4 m wide corridor (walls at y = +-2): five people walking the
# robot's way ahead of it (social forces) and five coming the other way (ORCA), each
# stream keeping to its right.
name: corridor_flow
description: ten people in a two-way corridor flow
duration: 16.0
goal_tolerance: 0.3
robot:
  start: [0.0, 0.0, 0.0, 0.0]
  goal: [14.0, 0.0]
humans:
- start: [2.0, -1.2, 0.0, 0.0]
  goal: [18.0, -1.2]
  model: sfm
- start: [4.5, -0.3, 0.0, 0.0]
  goal: [20.5, -0.3]
  model: sfm
- start: [7.0, -1.2, 0.0, 0.0]
  goal: [23.0, -1.2]
  model: sfm
- start: [9.5, -0.3, 0.0, 0.0]
  goal: [25.5, -0.3]
  model: sfm
- start: [12.0, -1.2, 0.0, 0.0]
  goal: [28.0, -1.2]
  model: sfm
- start: [14.0, 1.2, 3.1416, 0.0]
  goal: [-4.0, 1.2]
  model: orca
- start: [16.0, 0.3, 3.1416, 0.0]
  goal: [-2.0, 0.3]
  model: orca
- start: [18.0, 1.2, 3.1416, 0.0]
  goal: [0.0, 1.2]
  model: orca
- start: [20.0, 0.3, 3.1416, 0.0]
  goal: [2.0, 0.3]
  model: orca
- start: [22.0, 1.2, 3.1416, 0.0]
  goal: [4.0, 1.2]
  model: orca
walls:
- p1: [-6.0, 2.0]
  p2: [30.0, 2.0]
  free_side: [0.0, 0.0]
- p1: [-6.0, -2.0]
  p2: [30.0, -2.0]
  free_side: [0.0, 0.0]
