# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# An L-shaped corridor under a ceiling: a half wall, a yawed crate, a left turn, a pillar and a door.
# Shows: walls built from `wall` elements inside the boundary walls, a door (`z_bottom` = 0), a sign facing +y
# (`yaw_deg: 90`), areas that follow the turn.
# Units: metres, degrees.
name: example_lturn
description: An L-shaped corridor under a ceiling - a half wall, a crate, a left turn, a pillar and a door.
bounds: {lo: [0.0, -2.0, 0.0], hi: [18.0, 17.0, 3.0]}
elements:
  - {type: floor}
  - {type: ceiling}
  - {type: boundary_walls}
  - {type: wall, name: south, center: [8.5, -1.6], length: 17.0, height: 3.0}
  - {type: wall, name: east, center: [17.1, 7.65], length: 18.9, height: 3.0, yaw_deg: 90}
  - {type: wall, name: north, center: [6.95, 1.6], length: 13.9, height: 3.0}
  - {type: wall, name: west, center: [13.9, 9.3], length: 15.4, height: 3.0, yaw_deg: 90}
  - {type: box, name: half_wall, center: [6.0, -0.65, 1.5], size: [0.3, 1.7, 3.0], color: [160, 160, 150]}
  - {type: box, name: crate, center: [10.0, 0.8, 0.6], size: [1.0, 1.0, 1.2], yaw_deg: 20, color: [150, 110, 60]}
  - {type: cylinder, name: pillar, center: [15.5, 6.0, 1.5], radius: 0.3, height: 3.0}
  - {type: window_wall, name: door_wall, center: [15.5, 10.0], length: 3.2, height: 3.0,
     windows: [{offset: 0.6, width: 1.3, z_bottom: 0.0, z_top: 2.2}]}
  - {type: sign, center: [15.5, 16.95, 1.5], width: 1.2, height: 1.0, yaw_deg: 90}
areas:
  - {name: hall1, lo: [0.0, -2.0, 0.0], hi: [13.9, 1.6, 3.0]}
  - {name: corner, lo: [13.9, -2.0, 0.0], hi: [18.0, 4.0, 3.0]}
  - {name: hall2, lo: [13.9, 4.0, 0.0], hi: [18.0, 17.0, 3.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [14.9, 15.4, 0.9], hi: [16.1, 16.6, 2.1]}
route:
  - [1.0, 0.0, 1.5]
  - [4.5, 0.85, 1.5]
  - [7.5, 0.85, 1.5]
  - [9.0, -0.6, 1.5]
  - [11.0, -0.6, 1.5]
  - [14.5, 0.0, 1.5]
  - [15.5, 2.5, 1.5]
  - [16.4, 5.0, 1.5]
  - [16.4, 7.0, 1.5]
  - [16.1, 9.0, 1.3]
  - [16.1, 11.0, 1.3]
  - [15.5, 15.4, 1.5]
  - [15.5, 16.0, 1.5]
