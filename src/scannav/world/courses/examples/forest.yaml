# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# An open-topped 32 m hall with 15 trees at irregular places, crowns at different heights; the route
# weaves between them. Shows: tree parameters, a hand-written route, three areas.
# Units: metres, degrees.
name: example_forest
description: An open-topped 32 m hall with an irregular forest of trees, crowns at various heights.
bounds: {lo: [0.0, -5.0, 0.0], hi: [32.0, 5.0, 4.5]}
elements:
  - {type: floor}
  - {type: boundary_walls}
  - {type: tree, base: [4.0, 1.0], crown_radius: 1.1, crown_bottom: 1.2, crown_top: 3.8}
  - {type: tree, base: [5.0, -3.0], crown_radius: 0.9, crown_bottom: 1.5, crown_top: 4.0}
  - {type: tree, base: [8.0, -0.8], crown_radius: 1.0, crown_bottom: 1.0, crown_top: 3.5}
  - {type: tree, base: [8.5, 3.2], crown_radius: 1.0, crown_bottom: 2.0, crown_top: 4.2}
  - {type: tree, base: [11.5, 1.5], crown_radius: 1.2, crown_bottom: 1.4, crown_top: 3.9}
  - {type: tree, base: [12.0, -2.5], crown_radius: 0.8, crown_bottom: 1.1, crown_top: 3.3}
  - {type: tree, base: [15.5, -0.3], crown_radius: 1.1, crown_bottom: 1.8, crown_top: 4.2}
  - {type: tree, base: [16.0, 3.5], crown_radius: 0.8, crown_bottom: 1.3, crown_top: 3.6}
  - {type: tree, base: [16.5, -3.6], crown_radius: 0.8, crown_bottom: 1.6, crown_top: 3.8}
  - {type: tree, base: [19.5, 1.8], crown_radius: 1.0, crown_bottom: 1.2, crown_top: 3.4}
  - {type: tree, base: [20.0, -2.0], crown_radius: 1.0, crown_bottom: 2.2, crown_top: 4.3}
  - {type: tree, base: [23.5, 0.2], crown_radius: 1.2, crown_bottom: 1.5, crown_top: 4.0}
  - {type: tree, base: [24.0, 3.6], crown_radius: 0.8, crown_bottom: 1.0, crown_top: 3.0}
  - {type: tree, base: [24.5, -3.5], crown_radius: 0.8, crown_bottom: 1.4, crown_top: 3.6}
  - {type: tree, base: [27.5, -1.5], crown_radius: 0.9, crown_bottom: 1.7, crown_top: 3.9}
  - {type: sign, center: [31.95, 0.0, 1.5], width: 1.2, height: 1.0}
areas:
  - {name: a1, lo: [0.0, -5.0, 0.0], hi: [11.0, 5.0, 4.5]}
  - {name: a2, lo: [11.0, -5.0, 0.0], hi: [21.0, 5.0, 4.5]}
  - {name: a3, lo: [21.0, -5.0, 0.0], hi: [32.0, 5.0, 4.5]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [30.3, -0.8, 0.9], hi: [31.5, 0.8, 2.1]}
route:
  - [1.0, 0.0, 1.5]
  - [4.0, -1.2, 1.5]
  - [5.5, -1.2, 1.5]
  - [6.8, 0.9, 1.5]
  - [8.0, 1.3, 1.5]
  - [9.5, 0.8, 1.5]
  - [11.8, -0.7, 1.5]
  - [14.0, 1.8, 1.5]
  - [17.5, 1.4, 1.5]
  - [19.6, -0.3, 1.5]
  - [21.5, -1.5, 1.5]
  - [24.0, -1.85, 1.5]
  - [26.0, 0.3, 1.5]
  - [28.5, 0.8, 1.5]
  - [30.9, 0.0, 1.5]
