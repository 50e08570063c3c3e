# Circle crossing: 12 people evenly spaced on a 5 m circle (half a spacing off the
# robot's line), each walking through the centre to the opposite point (orca humans);
# the robot crosses from x = -6 to +6.
name: circle_crossing_12
description: 12 people crossing a 5 m circle, the robot through it
duration: 20.0
goal_tolerance: 0.3
robot:
  start: [-6.0, 0.0, 0.0, 0.0]
  goal: [6.0, 0.0]
humans:
- start: [4.8296, 1.2941, -2.8798, 0.0]
  goal: [-4.8296, -1.2941]
  model: orca
- start: [3.5355, 3.5355, -2.3562, 0.0]
  goal: [-3.5355, -3.5355]
  model: orca
- start: [1.2941, 4.8296, -1.8326, 0.0]
  goal: [-1.2941, -4.8296]
  model: orca
- start: [-1.2941, 4.8296, -1.309, 0.0]
  goal: [1.2941, -4.8296]
  model: orca
- start: [-3.5355, 3.5355, -0.7854, 0.0]
  goal: [3.5355, -3.5355]
  model: orca
- start: [-4.8296, 1.2941, -0.2618, 0.0]
  goal: [4.8296, -1.2941]
  model: orca
- start: [-4.8296, -1.2941, 0.2618, 0.0]
  goal: [4.8296, 1.2941]
  model: orca
- start: [-3.5355, -3.5355, 0.7854, 0.0]
  goal: [3.5355, 3.5355]
  model: orca
- start: [-1.2941, -4.8296, 1.309, 0.0]
  goal: [1.2941, 4.8296]
  model: orca
- start: [1.2941, -4.8296, 1.8326, 0.0]
  goal: [-1.2941, 4.8296]
  model: orca
- start: [3.5355, -3.5355, 2.3562, 0.0]
  goal: [-3.5355, 3.5355]
  model: orca
- start: [4.8296, -1.2941, 2.8798, 0.0]
  goal: [-4.8296, 1.2941]
  model: orca
