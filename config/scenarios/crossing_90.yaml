# 90-degree crossing: the human walks across the robot's path from its right. Both start at
# rest 5 m from the crossing point (5, 0), so with no avoidance they would meet there.
name: crossing_90
description: robot along +x, human along +y, straight lines crossing at (5, 0)
duration: 8.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [5.0, -5.0, 1.5707963267948966, 0.0], goal: [5.0, 5.0]}
