# The paper's unknown test course (SCAN, §4.2, §6.1, Figures 27-28): never trained on.
# A two-storey building, 32 m x 12 m. Storey height 3.5 m, a 0.2 m slab, so the
# upper floor is at z = 3.7 and its ceiling at 7.2 m (the bounds top).
#   ground floor: a 2.6 m corridor along x (y -1.3..1.3) with three rooms on each
#                 side (doors 1.2 m x 2.2 m), ending in a stair hall (x 22-32)
#   stairs:       16 solid steps from z 0 to 3.7 along +x (x 23.0-28.6), the only
#                 way up; the slab has a stairwell opening above them
#   upper floor:  a landing, then a corridor back along -x (y 1.8..6.0) with four
#                 trees and a net-like barrier (gap above it), and the red H on the
#                 west wall, facing the drone (sign yaw 180 deg)
# Route: corridor -> stairs -> landing -> upper corridor -> goal. Units: metres, degrees.
name: unknown
description: Two-storey building, rooms off a corridor, stairs, upper corridor with trees and a net (paper Figures 27-28).
bounds: {lo: [0.0, -6.0, 0.0], hi: [32.0, 6.0, 7.2]}

elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: outer_walls}
  - {type: ceiling, name: roof}
  - type: slab
    name: upper_floor
    lo: [0.0, -6.0]
    hi: [32.0, 6.0]
    z_bottom: 3.5
    z_top: 3.7
    openings:
      - {lo: [23.3, -1.4], hi: [28.6, 1.4]}   # stairwell
  - {type: stairs, name: staircase, start: [23.0, 0.0], yaw_deg: 0, z_from: 0.0, z_to: 3.7, steps: 16, tread: 0.35,
     width: 2.4}

  # ---- ground floor: corridor walls with doors (offsets along the wall from x = 11)
  - type: window_wall
    name: corridor_wall_north
    center: [11.0, 1.4]
    length: 22.0
    height: 3.5
    windows:
      - {offset: -7.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
      - {offset: 1.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
      - {offset: 8.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
  - type: window_wall
    name: corridor_wall_south
    center: [11.0, -1.4]
    length: 22.0
    height: 3.5
    windows:
      - {offset: -5.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
      - {offset: 3.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
      - {offset: 9.0, width: 1.2, z_bottom: 0.0, z_top: 2.2}
  # room dividers (north rooms y 1.5..6, south rooms y -6..-1.5) and the walls that
  # close the end rooms off from the stair hall
  - {type: wall, name: room_wall_n1, center: [8.0, 3.7],  length: 4.6, yaw_deg: 90, height: 3.5}
  - {type: wall, name: room_wall_n2, center: [16.0, 3.7], length: 4.6, yaw_deg: 90, height: 3.5}
  - {type: wall, name: room_wall_n3, center: [22.0, 3.7], length: 4.6, yaw_deg: 90, height: 3.5}
  - {type: wall, name: room_wall_s1, center: [8.0, -3.7],  length: 4.6, yaw_deg: 90, height: 3.5}
  - {type: wall, name: room_wall_s2, center: [16.0, -3.7], length: 4.6, yaw_deg: 90, height: 3.5}
  - {type: wall, name: room_wall_s3, center: [22.0, -3.7], length: 4.6, yaw_deg: 90, height: 3.5}
  # furniture
  - {type: box, name: table_n1, center: [4.0, 4.5, 0.4], size: [1.6, 0.8, 0.8], color: [140, 100, 60]}
  - {type: box, name: cupboard_s2, center: [12.0, -5.6, 1.0], size: [2.0, 0.6, 2.0], color: [140, 100, 60]}
  - {type: box, name: desk_n2, center: [12.5, 3.5, 0.4], size: [1.2, 0.7, 0.8], yaw_deg: 30, color: [140, 100, 60]}
  - {type: tree, name: plant_s1, base: [3.0, -4.0], trunk_radius: 0.08, crown_radius: 0.5, crown_bottom: 0.6,
     crown_top: 1.6}
  - {type: cylinder, name: pillar_hall, center: [30.0, -4.0, 1.75], radius: 0.3, height: 3.5}

  # ---- upper floor: wall between the stairwell side and the upper corridor
  - {type: wall, name: upper_wall, center: [14.0, 1.7], length: 28.0, base_z: 3.7, height: 3.5}
  # trees (base on the upper floor; crown heights above it)
  - {type: tree, name: upper_tree_1, base: [22.5, 4.8], base_z: 3.7, crown_radius: 0.8, crown_bottom: 1.3,
     crown_top: 3.0}
  - {type: tree, name: upper_tree_2, base: [19.0, 2.7], base_z: 3.7, crown_radius: 0.75, crown_bottom: 1.8,
     crown_top: 3.2}
  - {type: tree, name: upper_tree_3, base: [15.5, 4.8], base_z: 3.7, crown_radius: 0.8, crown_bottom: 1.2,
     crown_top: 3.1}
  - {type: tree, name: upper_tree_4, base: [12.5, 2.7], base_z: 3.7, crown_radius: 0.75, crown_bottom: 1.6,
     crown_top: 3.2}
  # a net-like barrier across the upper corridor, 2 m tall: fly over it
  - {type: net, name: upper_net, center: [8.0, 3.9], length: 4.2, yaw_deg: 90, base_z: 3.7, height: 2.0,
     pitch: 0.3}
  # goal: on the west wall; yaw 180 turns the H toward a drone flying along -x
  - {type: sign, name: goal_sign, center: [0.05, 3.9, 5.2], width: 1.4, height: 1.0, thickness: 0.1, yaw_deg: 180}

areas:
  - {name: ground_floor, lo: [0.0, -6.0, 0.0],  hi: [22.0, 6.0, 3.5]}
  - {name: stair_hall,   lo: [22.0, -6.0, 0.0], hi: [32.0, 6.0, 7.2]}
  - {name: upper_floor,  lo: [0.0, -6.0, 3.5],  hi: [22.0, 6.0, 7.2]}

start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [0.9, 3.2, 4.6], hi: [2.1, 4.6, 5.8]}

route:
  - [1.0, 0.0, 1.5]
  - [22.0, 0.0, 1.5]
  - [28.9, 0.0, 5.0]
  - [30.2, 1.0, 5.2]
  - [30.2, 3.9, 5.2]
  - [25.0, 3.0, 5.2]
  - [22.5, 2.9, 5.2]
  - [19.0, 4.6, 5.2]
  - [15.5, 2.9, 5.2]
  - [12.5, 4.6, 5.2]
  - [10.0, 3.9, 6.3]
  - [6.5, 3.9, 6.3]
  - [3.5, 3.9, 5.2]
  - [1.5, 3.9, 5.2]
