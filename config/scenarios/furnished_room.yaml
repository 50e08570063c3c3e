# A furnished room 12 m x 8 m (walls at x = -1, 11 and y = -4, 4): a table (2.4 m x 1.2 m)
# on the straight line from the robot to its goal, a sofa along the upper wall, a round
# plant, and two people: one crossing the room from top to bottom between the table and the
# plant, one walking along the room above the table towards the robot's start. The robot's
# route passes below the table (1 m from it) and then between the plant and the table.
name: furnished_room
description: a room with furniture and two people
duration: 18.0
goal_tolerance: 0.3
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 1.0]}
humans:
  - {start: [7.0, 2.8, -1.5707963267948966, 0.0], goal: [7.0, -3.2]}
  - {start: [9.5, 1.6, 3.141592653589793, 0.0], goal: [0.0, 1.6]}
walls:
  - {p1: [-1.0, -4.0], p2: [-1.0, 4.0], free_side: [0.0, 0.0]}
  - {p1: [11.0, -4.0], p2: [11.0, 4.0], free_side: [0.0, 0.0]}
  - {p1: [-1.0, -4.0], p2: [11.0, -4.0], free_side: [0.0, 0.0]}
  - {p1: [-1.0, 4.0], p2: [11.0, 4.0], free_side: [0.0, 0.0]}
obstacles:
  - {polygon: [[3.8, -0.6], [6.2, -0.6], [6.2, 0.6], [3.8, 0.6]]}   # table
  - {polygon: [[3.0, 3.1], [6.0, 3.1], [6.0, 4.0], [3.0, 4.0]]}     # sofa
  - {circle: {center: [8.0, -2.5], radius: 0.4}}                    # plant
route: [[0.0, 0.0], [3.0, -1.6], [7.0, -1.6], [10.0, 1.0]]
