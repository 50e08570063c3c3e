# Head-on in a 2.2 m wide corridor (walls at y = +-1.1). With 0.5 m radii the centres must
# stay within |y| <= 0.6, and passing needs 1 m between centres: only 0.2 m to spare, so
# both agents have to move aside, each by about half a metre (0.1 m from the inflated walls).
name: corridor
description: head-on passing between two straight walls 2.2 m apart
duration: 6.0
robot: {start: [0.0, 0.0, 0.0, 0.0], goal: [10.0, 0.0]}
humans:
  - {start: [10.0, 0.0, 3.141592653589793, 0.0], goal: [0.0, 0.0]}
walls:
  - {p1: [-2.0, 1.1], p2: [12.0, 1.1], free_side: [0.0, 0.0]}
  - {p1: [-2.0, -1.1], p2: [12.0, -1.1], free_side: [0.0, 0.0]}
