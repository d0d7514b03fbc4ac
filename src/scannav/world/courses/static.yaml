# The paper's static training course (SCAN, §4.1, Figures 5-6, 9-10), sized for an
# AscTec Pelican (0.65 m across, 0.33 m collision sphere). An open-topped hall,
# 50 m along x, 9 m wide, 4 m high; the bounds top (4 m) is the flight ceiling.
#   area1 (x 0-15):  ten staggered trees with crowns at different heights
#   area2 (x 15-33): two walls with windows at different heights and sides, then a
#                    wall spanning the hall whose only opening is the mouth of a
#                    curved orange pipe flown at 1.5 m (Figure 26)
#   area3 (x 33-50): three nets (gap above, gap below, gap at the side), then the
#                    red "H" sign on the end wall, facing the start
# Free slots at x = 19.5, 24.5, 37.5 and 42.5 hold the moving walls and nets of
# the dynamic course (dynamic.yaml includes this file). Units: metres, degrees.
name: static
description: Trees, windows, curved pipe and nets in a 50 m hall (paper Figures 5-6).
bounds: {lo: [0.0, -4.5, 0.0], hi: [50.0, 4.5, 4.0]}

elements:
  - {type: floor, name: floor}
  - {type: boundary_walls, name: hall_walls}

  # ---- area 1: trees (crown_bottom / crown_top are heights above the ground)
  - {type: tree, name: tree_1,  base: [4.0,  0.0],  crown_radius: 1.0, crown_bottom: 1.6, crown_top: 3.6}
  - {type: tree, name: tree_2,  base: [4.5,  3.0],  crown_radius: 0.9, crown_bottom: 1.4, crown_top: 3.4}
  - {type: tree, name: tree_3,  base: [4.5, -3.0],  crown_radius: 0.9, crown_bottom: 1.8, crown_top: 3.8}
  - {type: tree, name: tree_4,  base: [7.5,  1.6],  crown_radius: 1.0, crown_bottom: 2.0, crown_top: 3.8}
  - {type: tree, name: tree_5,  base: [7.5, -1.6],  crown_radius: 1.0, crown_bottom: 1.2, crown_top: 3.2}
  - {type: tree, name: tree_6,  base: [10.5, 0.0],  crown_radius: 1.1, crown_bottom: 1.5, crown_top: 3.7}
  - {type: tree, name: tree_7,  base: [10.5, 3.2],  crown_radius: 0.9, crown_bottom: 1.6, crown_top: 3.4}
  - {type: tree, name: tree_8,  base: [10.5, -3.2], crown_radius: 0.9, crown_bottom: 2.0, crown_top: 3.6}
  - {type: tree, name: tree_9,  base: [13.0, 1.8],  crown_radius: 0.8, crown_bottom: 1.3, crown_top: 3.0}
  - {type: tree, name: tree_10, base: [13.0, -1.8], crown_radius: 0.8, crown_bottom: 1.7, crown_top: 3.5}

  # ---- area 2: window walls (yaw 90: the wall's own axis is +y, offsets are y)
  - type: window_wall
    name: window_wall_1
    center: [17.0, 0.0]
    length: 9.0
    yaw_deg: 90
    height: 4.0
    windows:
      - {offset: 2.0, width: 1.3, z_bottom: 1.0, z_top: 2.3}
      - {offset: -2.6, width: 1.4, z_bottom: 2.2, z_top: 3.5}
  - type: window_wall
    name: window_wall_2
    center: [22.0, 0.0]
    length: 9.0
    yaw_deg: 90
    height: 4.0
    windows:
      - {offset: -1.0, width: 1.2, z_bottom: 0.6, z_top: 1.9}
      - {offset: 2.8, width: 1.4, z_bottom: 1.9, z_top: 3.2}

  # ---- area 2: the curved pipe (inner 1.5 m x 1.5 m, centreline at z = 1.5) ...
  # The paper gives no size ("narrow and curved", Figure 26). 1.5 m leaves the 0.65 m
  # Pelican 0.42 m of play each side of the centreline; the first version's 1.1 m left
  # 0.22 m, less than one rotation step's drift, and PPO never learnt to enter it
  # (reports/notes.md).
  - type: pipe
    name: pipe
    start: [26.5, -2.0]
    heading_deg: 0
    z: 1.5
    inner_width: 1.5
    inner_height: 1.5
    wall: 0.1
    sections:
      - {straight: 0.5}
      - {arc_deg: 35, radius: 3.5}
      - {arc_deg: -35, radius: 3.5}
      - {straight: 1.8}
  # ... and the wall it pierces: its only opening is the pipe's mouth (outer section
  # 1.7 m x 1.7 m at y = -0.734, z = 1.5), 2 cm smaller so that wall and pipe overlap.
  - type: window_wall
    name: pipe_wall
    center: [32.0, 0.0]
    length: 9.0
    yaw_deg: 90
    height: 4.0
    color: [190, 175, 145]
    windows:
      - {offset: -0.734, width: 1.66, z_bottom: 0.67, z_top: 2.33}

  # ---- area 3: nets (0.25 m pitch, 4 cm strands: 21 cm holes, far smaller than the drone)
  - {type: net, name: net_low,  center: [35.0, 0.0],  length: 9.0, yaw_deg: 90, base_z: 0.0, height: 2.2}
  - {type: net, name: net_high, center: [40.0, 0.0],  length: 9.0, yaw_deg: 90, base_z: 1.6, height: 2.4}
  - {type: net, name: net_side, center: [45.0, -1.5], length: 6.0, yaw_deg: 90, base_z: 0.0, height: 4.0}

  # ---- goal: the red H on the end wall; its local -x face (the H) faces the start
  - {type: sign, name: goal_sign, center: [49.95, 0.0, 1.6], width: 1.6, height: 1.2, thickness: 0.1}

areas:
  - {name: area1, lo: [0.0, -4.5, 0.0],  hi: [15.0, 4.5, 4.0]}
  - {name: area2, lo: [15.0, -4.5, 0.0], hi: [33.0, 4.5, 4.0]}
  - {name: area3, lo: [33.0, -4.5, 0.0], hi: [50.0, 4.5, 4.0]}

start: {lo: [0.7, -0.3, 1.2], hi: [1.3, 0.3, 1.8], yaw_deg: 0}
goal: {lo: [48.3, -0.8, 1.0], hi: [49.5, 0.8, 2.2]}

# A flyable reference path (>= 0.45 m from all geometry, checked by the tests).
route:
  - [1.0, 0.0, 1.5]
  - [2.6, -1.5, 1.5]
  - [4.3, -1.55, 1.5]
  - [6.0, -0.5, 1.5]
  - [7.5, 0.0, 1.5]
  - [9.0, 1.0, 1.5]
  - [9.8, 1.65, 1.5]
  - [11.2, 1.65, 1.5]
  - [12.0, 0.8, 1.5]
  - [13.0, 0.0, 1.5]
  - [15.0, 1.0, 1.6]
  - [16.2, 2.0, 1.65]
  - [17.8, 2.0, 1.65]
  - [19.5, 1.0, 1.45]
  - [21.2, -1.0, 1.25]
  - [22.8, -1.0, 1.25]
  - [25.5, -2.0, 1.5]
  - {follow: pipe}
  - [33.6, -0.734, 1.5]
  - [34.3, -0.5, 2.9]
  - [35.7, -0.5, 2.9]
  - [39.2, 0.0, 0.95]
  - [40.8, 0.0, 0.95]
  - [44.2, 3.0, 1.5]
  - [45.8, 3.0, 1.5]
  - [48.9, 0.0, 1.6]
