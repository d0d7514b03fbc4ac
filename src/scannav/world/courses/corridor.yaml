# The easiest possible course: an empty straight corridor, 12 m x 3 m x 3 m, with
# the red H at its end.
name: corridor
description: Empty straight 12 m corridor with the goal at its end.
bounds: {lo: [0.0, -1.5, 0.0], hi: [12.0, 1.5, 3.0]}

elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: corridor_walls}
  - {type: sign, name: goal_sign, center: [11.95, 0.0, 1.5], width: 1.2, height: 1.0, thickness: 0.1}

areas:
  - {name: area1, lo: [0.0, -1.5, 0.0], hi: [6.0, 1.5, 3.0]}
  - {name: area2, lo: [6.0, -1.5, 0.0], hi: [12.0, 1.5, 3.0]}

start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [10.4, -0.6, 0.9], hi: [11.4, 0.6, 2.1]}

route:
  - [1.0, 0.0, 1.5]
  - [10.9, 0.0, 1.5]
