# Example course (docs/course_format.md, "Example courses"), hand-written; no policy trains on it.
# A hall with a pillar and a 12-step staircase up to a mezzanine slab, a half wall on the mezzanine
# and the goal on it, 3.9 m up. Shows: `stairs`, a `slab` without openings, a goal and sign on an upper level.
# Units: metres, degrees.
name: example_mezzanine
description: A hall with a pillar, a staircase up to a mezzanine slab, a half wall on the mezzanine and the goal on it.
bounds: {lo: [0.0, -4.0, 0.0], hi: [24.0, 4.0, 5.0]}
elements:
  - {type: floor}
  - {type: ceiling}
  - {type: boundary_walls}
  - {type: cylinder, name: pillar, center: [4.5, -0.9, 2.5], radius: 0.4, height: 5.0}
  - {type: stairs, name: stairs, start: [8.0, 0.0], yaw_deg: 0, z_from: 0.0, z_to: 2.4, steps: 12, tread: 0.5, width: 3.0}
  - {type: slab, name: mezzanine, lo: [14.0, -4.0], hi: [24.0, 4.0], z_bottom: 2.2, z_top: 2.4, openings: []}
  - {type: box, name: half_wall, center: [18.0, -1.75, 3.7], size: [0.3, 4.5, 2.6], color: [170, 170, 160]}
  - {type: sign, center: [23.95, 0.0, 3.9], width: 1.2, height: 1.0}
areas:
  - {name: ground, lo: [0.0, -4.0, 0.0], hi: [8.0, 4.0, 5.0]}
  - {name: stair, lo: [8.0, -4.0, 0.0], hi: [14.0, 4.0, 5.0]}
  - {name: upper, lo: [14.0, -4.0, 0.0], hi: [24.0, 4.0, 5.0]}
start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [22.3, -0.8, 3.2], hi: [23.5, 0.8, 4.4]}
route:
  - [1.0, 0.0, 1.5]
  - [4.5, 0.5, 1.5]
  - [7.5, 0.0, 1.5]
  - [14.0, 0.0, 3.6]
  - [16.5, 1.6, 3.7]
  - [19.5, 1.6, 3.7]
  - [22.9, 0.0, 3.8]
