# A 20 m slalom for the start-state ablation (paper §3.1): four half walls that
# alternate sides, so a policy started only at the course start (D) must learn
# each wall before it ever sees the next, while RSP/CSS starts show it every wall
# from the first update. Cheap to render (a box room), long enough for the claim.
name: slalom
description: 20 m room with four alternating half walls (start-state ablation).
bounds: {lo: [0.0, -2.5, 0.0], hi: [20.0, 2.5, 3.0]}

elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: room_walls}
  - {type: box, name: half_wall_1, center: [4.0, -1.0, 1.5], size: [0.3, 3.0, 3.0]}
  - {type: box, name: half_wall_2, center: [8.0, 1.0, 1.5], size: [0.3, 3.0, 3.0]}
  - {type: box, name: half_wall_3, center: [12.0, -1.0, 1.5], size: [0.3, 3.0, 3.0]}
  - {type: box, name: half_wall_4, center: [16.0, 1.0, 1.5], size: [0.3, 3.0, 3.0]}
  - {type: sign, name: goal_sign, center: [19.95, 0.0, 1.5], width: 1.2, height: 1.0, thickness: 0.1}

areas:
  - {name: area1, lo: [0.0, -2.5, 0.0], hi: [10.0, 2.5, 3.0]}
  - {name: area2, lo: [10.0, -2.5, 0.0], hi: [20.0, 2.5, 3.0]}

start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [18.4, -0.7, 0.9], hi: [19.4, 0.7, 2.1]}

route:
  - [1.0, 0.0, 1.5]
  - [4.0, 1.5, 1.5]
  - [8.0, -1.5, 1.5]
  - [12.0, 1.5, 1.5]
  - [16.0, -1.5, 1.5]
  - [18.9, 0.0, 1.5]
