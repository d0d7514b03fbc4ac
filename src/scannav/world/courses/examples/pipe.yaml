# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# A wall whose only opening is a straight pipe, a second wall pierced by a pipe that bends right,
# then two nets (gap at the side, gap below). Shows: pipes with `{follow: <pipe>}` in the route, window
# openings 2 cm smaller than a pipe's outer section so wall and pipe overlap.
# Units: metres, degrees.
name: example_pipe
description: A wall whose only opening is a straight pipe, then a right-bending pipe through a second wall, then nets.
bounds: {lo: [0.0, -4.0, 0.0], hi: [36.0, 4.0, 4.0]}
elements:
  - {type: floor}
  - {type: boundary_walls}
  - {type: pipe, name: pipe_a, start: [6.0, 1.5], heading_deg: 0, z: 1.6, inner_width: 1.5, inner_height: 1.5,
     sections: [{straight: 4.0}]}
  - {type: window_wall, center: [8.0, 0.0], length: 8.0, yaw_deg: 90, height: 4.0,
     windows: [{offset: 1.5, width: 1.66, z_bottom: 0.77, z_top: 2.43}]}
  - {type: pipe, name: pipe_b, start: [15.0, 0.0], heading_deg: 0, z: 1.5, inner_width: 1.5, inner_height: 1.5,
     sections: [{straight: 0.5}, {arc_deg: -30, radius: 4.0}, {straight: 1.0}]}
  - {type: window_wall, center: [15.3, 0.0], length: 8.0, yaw_deg: 90, height: 4.0, color: [190, 175, 145],
     windows: [{offset: 0.0, width: 1.66, z_bottom: 0.67, z_top: 2.33}]}
  - {type: net, center: [25.0, 1.0], length: 6.0, yaw_deg: 90, height: 4.0}
  - {type: net, center: [30.0, 0.0], length: 8.0, yaw_deg: 90, height: 2.1, base_z: 1.9}
  - {type: sign, center: [35.95, 0.0, 1.5], width: 1.2, height: 1.0}
areas:
  - {name: a1, lo: [0.0, -4.0, 0.0], hi: [12.0, 4.0, 4.0]}
  - {name: a2, lo: [12.0, -4.0, 0.0], hi: [22.0, 4.0, 4.0]}
  - {name: a3, lo: [22.0, -4.0, 0.0], hi: [36.0, 4.0, 4.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [34.3, -0.8, 0.9], hi: [35.5, 0.8, 2.1]}
route:
  - [1.0, 0.0, 1.5]
  - [4.5, 1.5, 1.6]
  - {follow: pipe_a}
  - [12.5, 0.0, 1.5]
  - [14.5, 0.0, 1.5]
  - {follow: pipe_b}
  - [21.0, -2.0, 1.5]
  - [25.0, -2.9, 1.5]
  - [30.0, 0.0, 1.0]
  - [34.9, 0.0, 1.5]
