# The paper's dynamic training course (SCAN, §4.1, Figures 7-8): the static course
# plus two moving walls and two moving nets.
#  * Walls (4.5 m of a 9 m hall) slide along y until they reach a side wall:
#    travel limits are the hall walls, s in [-2.25, 2.25] m.
#  * Nets (1.2 m tall, full width) rise and fall between the ground and 3.0 m:
#    bottom from 0 to 1.8 m, top from 1.2 to 3.0 m.
#  * Obstacles move "at a constant speed", "slightly slower than the UAV" (paper
#    §4.1, §6): one step per UAV action (WorldConfig.mover_every_n_actions = 1),
#    walls 0.5 m per action (the UAV flies up to 0.6 m), nets 0.2 m per action (the
#    UAV climbs up to 0.3 m). The paper's "one step every three UAV moves" at the
#    same average speed (1.5 m / 0.6 m steps, mover_every_n_actions = 3) swept a wall
#    2.5x faster than the UAV can fly during its step (reports/notes.md).
# s0 places each mover off the reference route; episodes re-randomise them (§6).
#
# The route is the static course's except where it crosses a mover. A wall over
# half the hall always covers the hall's centre line, and the static route crossed
# wall 1 at y = 1.0, clear for 3 consecutive actions of every 18: the
# privileged route follower and the nearest-safe teacher could not fly it (0 of 30
# and 8 of 20 episodes from the start with the movers' phases drawn, 2026-12-24,
# reports/notes.md). Here it crosses each wall on the side the wall leaves open at
# s0, 2.1 m and 2.5 m off the centre line, and passes over net 1 at 2.5 m and
# under net 2 at 0.7 m: each crossing is clear (0.33 m) for 7 to 9 consecutive
# actions of every 18, the movers' period. The route is a reference (areas, RSP/
# CSS, the motivation potential, a navigator's default waypoints); success is the
# goal region, so a policy's success does not depend on it.
include: static
name: dynamic
description: The static course with two sliding walls and two rising/falling nets (paper Figures 7-8).

elements:
  - {type: box, name: moving_wall_1, center: [19.5, 0.0, 2.0], size: [0.2, 4.5, 4.0], color: [120, 140, 175]}
  - {type: box, name: moving_wall_2, center: [24.5, 0.0, 2.0], size: [0.2, 4.5, 4.0], color: [120, 140, 175]}
  - {type: net, name: moving_net_1, center: [37.5, 0.0], length: 9.0, yaw_deg: 90, base_z: 0.0, height: 1.2,
     color: [70, 30, 30]}
  - {type: net, name: moving_net_2, center: [42.5, 0.0], length: 9.0, yaw_deg: 90, base_z: 0.0, height: 1.2,
     color: [70, 30, 30]}

movers:
  - {name: moving_wall_1, elements: [moving_wall_1], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.5, s0: -2.25}
  - {name: moving_wall_2, elements: [moving_wall_2], axis: [0, 1, 0], limits: [-2.25, 2.25], step: 0.5, s0: 2.25}
  - {name: moving_net_1, elements: [moving_net_1], axis: [0, 0, 1], limits: [0.0, 1.8], step: 0.2, s0: 0.0}
  - {name: moving_net_2, elements: [moving_net_2], axis: [0, 0, 1], limits: [0.0, 1.8], step: 0.2, s0: 1.8}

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
  - [17.8, 2.0, 1.65]    # out of window_wall_1's window at y = 2.0 ...
  - [20.4, 2.2, 1.5]     # ... across moving wall 1 at y ~ 2.1 (open at s0 = -2.25) ...
  - [21.2, -1.0, 1.25]   # ... then to window_wall_2's window at y = -1.0
  - [22.8, -1.0, 1.25]
  - [24.0, -2.5, 1.4]    # across moving wall 2 at y = -2.5 (open at s0 = +2.25)
  - [25.1, -2.5, 1.5]
  - [25.5, -2.0, 1.5]
  - {follow: pipe}
  - [33.6, -0.734, 1.5]
  - [34.3, -0.5, 2.9]    # over net_low ...
  - [35.7, -0.5, 2.9]
  - [37.9, -0.3, 2.5]    # ... and over moving net 1 (down at s0: 0-1.2 m) ...
  - [39.2, 0.0, 0.95]    # ... then under net_high
  - [40.8, 0.0, 0.95]
  - [42.5, 1.0, 0.7]     # under moving net 2 (up at s0: 1.8-3.0 m)
  - [44.2, 3.0, 1.5]     # net_side's gap at y > 1.5
  - [45.8, 3.0, 1.5]
  - [48.9, 0.0, 1.6]
