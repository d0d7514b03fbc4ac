# A small, fast course for learning tests: a 10 m x 5 m x 3 m room with a pillar
# and a half-width wall to weave around, and the red H on the end wall.
name: tiny
description: 10 m room with a pillar and a half wall (fast learning tests).
bounds: {lo: [0.0, -2.5, 0.0], hi: [10.0, 2.5, 3.0]}

elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: room_walls}
  - {type: cylinder, name: pillar, center: [4.0, 0.4, 1.5], radius: 0.5, height: 3.0}
  - {type: box, name: half_wall, center: [6.8, -1.3, 1.5], size: [0.6, 2.4, 3.0]}
  - {type: sign, name: goal_sign, center: [9.95, 0.0, 1.5], width: 1.2, height: 1.0, thickness: 0.1}

areas:
  - {name: area1, lo: [0.0, -2.5, 0.0], hi: [5.0, 2.5, 3.0]}
  - {name: area2, lo: [5.0, -2.5, 0.0], hi: [10.0, 2.5, 3.0]}

start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [8.4, -0.7, 0.9], hi: [9.4, 0.7, 2.1]}

route:
  - [1.0, 0.0, 1.5]
  - [2.8, -0.9, 1.5]
  - [4.0, -1.1, 1.5]
  - [6.8, 0.9, 1.5]
  - [8.9, 0.0, 1.5]
