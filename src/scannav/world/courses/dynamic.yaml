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
