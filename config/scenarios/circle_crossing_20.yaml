# Circle crossing: 20 people evenly spaced on a 5 m circle (half a spacing off the
# robot's line), each walking through the centre to the opposite point (orca humans);
# the robot crosses from x = -6 to +6.
name: circle_crossing_20
description: 20 people crossing a 5 m circle, the robot through it
duration: 20.0
goal_tolerance: 0.3
robot:
  start: [-6.0, 0.0, 0.0, 0.0]
  goal: [6.0, 0.0]
humans:
- start: [4.9384, 0.7822, -2.9845, 0.0]
  goal: [-4.9384, -0.7822]
  model: orca
- start: [4.455, 2.27, -2.6704, 0.0]
  goal: [-4.455, -2.27]
  model: orca
- start: [3.5355, 3.5355, -2.3562, 0.0]
  goal: [-3.5355, -3.5355]
  model: orca
- start: [2.27, 4.455, -2.042, 0.0]
  goal: [-2.27, -4.455]
  model: orca
- start: [0.7822, 4.9384, -1.7279, 0.0]
  goal: [-0.7822, -4.9384]
  model: orca
- start: [-0.7822, 4.9384, -1.4137, 0.0]
  goal: [0.7822, -4.9384]
  model: orca
- start: [-2.27, 4.455, -1.0996, 0.0]
  goal: [2.27, -4.455]
  model: orca
- start: [-3.5355, 3.5355, -0.7854, 0.0]
  goal: [3.5355, -3.5355]
  model: orca
- start: [-4.455, 2.27, -0.4712, 0.0]
  goal: [4.455, -2.27]
  model: orca
- start: [-4.9384, 0.7822, -0.1571, 0.0]
  goal: [4.9384, -0.7822]
  model: orca
- start: [-4.9384, -0.7822, 0.1571, 0.0]
  goal: [4.9384, 0.7822]
  model: orca
- start: [-4.455, -2.27, 0.4712, 0.0]
  goal: [4.455, 2.27]
  model: orca
- start: [-3.5355, -3.5355, 0.7854, 0.0]
  goal: [3.5355, 3.5355]
  model: orca
- start: [-2.27, -4.455, 1.0996, 0.0]
  goal: [2.27, 4.455]
  model: orca
- start: [-0.7822, -4.9384, 1.4137, 0.0]
  goal: [0.7822, 4.9384]
  model: orca
- start: [0.7822, -4.9384, 1.7279, 0.0]
  goal: [-0.7822, 4.9384]
  model: orca
- start: [2.27, -4.455, 2.042, 0.0]
  goal: [-2.27, 4.455]
  model: orca
- start: [3.5355, -3.5355, 2.3562, 0.0]
  goal: [-3.5355, 3.5355]
  model: orca
- start: [4.455, -2.27, 2.6704, 0.0]
  goal: [-4.455, 2.27]
  model: orca
- start: [4.9384, -0.7822, 2.9845, 0.0]
  goal: [-4.9384, 0.7822]
  model: orca
