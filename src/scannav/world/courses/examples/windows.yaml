# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# Four window walls (one or two openings each, at different heights and sides) and two nets: one
# with a gap above it, one with a gap at its side. Shows: window offsets along a wall of yaw 90 (y offsets),
# colours, a net that does not span the hall, and a route that climbs and descends between openings.
# Units: metres, degrees.
name: example_windows
description: Four window walls and two nets across a 36 m hall, openings on alternating sides and heights.
bounds: {lo: [0.0, -4.0, 0.0], hi: [36.0, 4.0, 4.0]}
elements:
  - {type: floor}
  - {type: boundary_walls}
  - {type: window_wall, center: [5.0, 0.0], length: 8.0, yaw_deg: 90, height: 4.0,
     windows: [{offset: -2.0, width: 1.5, z_bottom: 0.8, z_top: 2.3}]}
  - {type: window_wall, center: [10.0, 0.0], length: 8.0, yaw_deg: 90, height: 4.0, color: [120, 160, 200],
     windows: [{offset: 2.2, width: 1.4, z_bottom: 1.8, z_top: 3.3}, {offset: -1.0, width: 1.3, z_bottom: 0.4, z_top: 1.7}]}
  - {type: net, center: [15.0, 0.0], length: 8.0, yaw_deg: 90, height: 2.2}
  - {type: window_wall, center: [20.0, 0.0], length: 8.0, yaw_deg: 90, height: 4.0, color: [200, 180, 120],
     windows: [{offset: 0.5, width: 1.6, z_bottom: 1.0, z_top: 2.6}]}
  - {type: net, center: [25.0, -1.0], length: 6.0, yaw_deg: 90, height: 4.0}
  - {type: window_wall, center: [30.0, 0.0], length: 8.0, yaw_deg: 90, height: 4.0,
     windows: [{offset: -2.4, width: 1.4, z_bottom: 1.5, z_top: 2.9}]}
  - {type: sign, center: [35.95, 0.0, 1.5], width: 1.2, height: 1.0}
areas:
  - {name: a1, lo: [0.0, -4.0, 0.0], hi: [12.5, 4.0, 4.0]}
  - {name: a2, lo: [12.5, -4.0, 0.0], hi: [22.5, 4.0, 4.0]}
  - {name: a3, lo: [22.5, -4.0, 0.0], hi: [36.0, 4.0, 4.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [34.3, -0.8, 0.9], hi: [35.5, 0.8, 2.1]}
route:
  - [1.0, 0.0, 1.5]
  - [3.5, -2.0, 1.55]
  - [6.5, -2.0, 1.55]
  - [8.5, -1.0, 1.05]
  - [11.5, -1.0, 1.05]
  - [14.0, 0.0, 2.9]
  - [16.0, 0.0, 2.9]
  - [18.5, 0.5, 1.8]
  - [21.5, 0.5, 1.8]
  - [25.0, 3.0, 1.8]
  - [26.2, 2.9, 1.9]
  - [28.0, -2.4, 2.2]
  - [31.5, -2.4, 2.2]
  - [34.9, 0.0, 1.5]
