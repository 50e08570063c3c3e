# Circle crossing: 6 people evenly spaced on a 5 m circle (half a spacing off the
# robot's line), each walking through the centre to the opposite point (each an IBR human unless --human says otherwise);
# the robot crosses from x = -6 to +6.
name: circle_crossing_6
description: 6 people crossing a 5 m circle, the robot through it
duration: 20.0
goal_tolerance: 0.3
robot:
  start: [-6.0, 0.0, 0.0, 0.0]
  goal: [6.0, 0.0]
humans:
- start: [4.3301, 2.5, -2.618, 0.0]
  goal: [-4.3301, -2.5]
- start: [0.0, 5.0, -1.5708, 0.0]
  goal: [-0.0, -5.0]
- start: [-4.3301, 2.5, -0.5236, 0.0]
  goal: [4.3301, -2.5]
- start: [-4.3301, -2.5, 0.5236, 0.0]
  goal: [4.3301, 2.5]
- start: [-0.0, -5.0, 1.5708, 0.0]
  goal: [0.0, 5.0]
- start: [4.3301, -2.5, 2.618, 0.0]
  goal: [-4.3301, 2.5]
