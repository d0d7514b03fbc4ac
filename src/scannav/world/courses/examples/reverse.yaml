# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# Flown along -x, from x = 29 to the sign at x = 0: pillars, two yawed crates, a half wall and a low
# wall to climb over. Shows: a start facing `yaw_deg: 180`, a sign facing a drone flying along -x, areas listed
# in route order, not in x order.
# Units: metres, degrees.
name: example_reverse
description: Flown along -x - pillars, yawed crates, a half wall and a low wall to climb over.
bounds: {lo: [0.0, -4.0, 0.0], hi: [30.0, 4.0, 4.0]}
elements:
  - {type: floor}
  - {type: boundary_walls}
  - {type: cylinder, center: [24.0, 1.5, 2.0], radius: 0.5, height: 4.0}
  - {type: cylinder, center: [24.0, -2.0, 2.0], radius: 0.4, height: 4.0}
  - {type: cylinder, center: [19.0, 0.0, 2.0], radius: 0.6, height: 4.0, color: [90, 90, 110]}
  - {type: cylinder, center: [19.0, 3.0, 2.0], radius: 0.4, height: 4.0}
  - {type: cylinder, center: [19.0, -3.0, 2.0], radius: 0.4, height: 4.0}
  - {type: box, center: [14.0, -1.2, 0.5], size: [1.2, 1.2, 1.0], yaw_deg: 30, color: [150, 110, 60]}
  - {type: box, center: [14.0, 2.0, 1.0], size: [1.5, 1.0, 2.0], yaw_deg: -20, color: [150, 110, 60]}
  - {type: box, center: [9.0, -1.5, 2.0], size: [0.3, 5.0, 4.0]}
  - {type: box, center: [5.0, 0.0, 0.6], size: [0.3, 8.0, 1.2], color: [180, 60, 60]}
  - {type: sign, center: [0.05, 0.0, 1.5], width: 1.2, height: 1.0, yaw_deg: 180}
areas:
  - {name: a1, lo: [20.0, -4.0, 0.0], hi: [30.0, 4.0, 4.0]}
  - {name: a2, lo: [10.0, -4.0, 0.0], hi: [20.0, 4.0, 4.0]}
  - {name: a3, lo: [0.0, -4.0, 0.0], hi: [10.0, 4.0, 4.0]}
start: {lo: [28.7, -0.3, 1.2], hi: [29.3, 0.3, 1.8], yaw_deg: 180}
goal: {lo: [0.8, -0.8, 0.9], hi: [2.0, 0.8, 2.1]}
route:
  - [29.0, 0.0, 1.5]
  - [26.0, -0.2, 1.5]
  - [24.0, -0.3, 1.5]
  - [19.0, 1.6, 1.5]
  - [16.0, 0.4, 1.5]
  - [14.0, 0.35, 1.5]
  - [12.0, 1.5, 1.5]
  - [10.5, 2.5, 1.5]
  - [7.5, 2.5, 1.8]
  - [6.0, 2.0, 2.2]
  - [4.0, 1.0, 2.2]
  - [1.4, 0.0, 1.5]
