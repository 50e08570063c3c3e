# Overtaking: a slow human ahead on the robot's line. The human already walks at 0.5 m/s and
# drifts toward a goal 5 m ahead and 0.8 m to the left, where it stops; the robot comes from
# behind at 1 m/s toward a goal 14 m away and passes the human as it arrives there. (The
# planners have no preferred speed, so a planning human with a far goal would speed up to
# the limit and never be overtaken: hence the near goal. The human's PI includes its
# settling at that goal, where the direction to the goal turns quickly.)
name: overtaking
description: robot overtakes a slower human walking the same way
duration: 8.0
robot: {start: [0.0, 0.0, 0.0, 1.0], goal: [14.0, 0.0]}
humans:
  - {start: [3.0, 0.0, 0.0, 0.5], goal: [8.0, 0.8]}
