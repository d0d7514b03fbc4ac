# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# Two trees, a wall sliding across half the hall, a rising and falling net, a window wall and a
# second, slower sliding wall. Shows: `movers` on boxes and nets (axis y and z, limits, step, s0); the route keeps
# its clearance with every mover at s0.
# Units: metres, degrees.
name: example_movers
description: Trees, a sliding wall, a rising net, a window wall and a slower sliding wall in a 40 m hall.
bounds: {lo: [0.0, -4.5, 0.0], hi: [40.0, 4.5, 4.0]}
elements:
  - {type: floor}
  - {type: boundary_walls}
  - {type: tree, base: [4.0, 1.5], crown_radius: 1.0, crown_bottom: 1.5, crown_top: 3.6}
  - {type: tree, base: [5.0, -2.0], crown_radius: 1.0, crown_bottom: 1.2, crown_top: 3.4}
  - {type: box, name: slider_1, center: [10.0, 0.0, 2.0], size: [0.2, 4.5, 4.0], color: [110, 150, 170]}
  - {type: net, name: lift_net, center: [16.0, 0.0], length: 9.0, yaw_deg: 90, height: 1.2, color: [60, 40, 30]}
  - {type: window_wall, center: [22.0, 0.0], length: 9.0, yaw_deg: 90, height: 4.0,
     windows: [{offset: 1.5, width: 1.5, z_bottom: 0.9, z_top: 2.4}]}
  - {type: box, name: slider_2, center: [28.0, 0.0, 2.0], size: [0.2, 4.5, 4.0], color: [170, 130, 110]}
  - {type: tree, base: [33.0, -1.0], crown_radius: 1.0, crown_bottom: 1.6, crown_top: 3.8}
  - {type: sign, center: [39.95, 0.0, 1.5], width: 1.2, height: 1.0}
movers:
  - {name: slider_1, elements: [slider_1], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.5, s0: 2.25}
  - {name: lift_net, elements: [lift_net], axis: [0, 0, 1], limits: [0.0, 1.8], step: 0.2, s0: 1.8}
  - {name: slider_2, elements: [slider_2], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.4, s0: -2.25}
areas:
  - {name: a1, lo: [0.0, -4.5, 0.0], hi: [13.0, 4.5, 4.0]}
  - {name: a2, lo: [13.0, -4.5, 0.0], hi: [25.0, 4.5, 4.0]}
  - {name: a3, lo: [25.0, -4.5, 0.0], hi: [40.0, 4.5, 4.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [38.3, -0.8, 0.9], hi: [39.5, 0.8, 2.1]}
route:
  - [1.0, 0.0, 1.5]
  - [4.5, -0.2, 1.5]
  - [10.0, -2.2, 1.5]
  - [16.0, -1.0, 1.0]
  - [21.0, 1.5, 1.65]
  - [23.0, 1.5, 1.65]
  - [28.0, 2.2, 1.5]
  - [31.0, 1.5, 1.5]
  - [38.9, 0.0, 1.5]
