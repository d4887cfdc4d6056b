name: obstacle_on_path_straight
description: >-
  Beyond the seed (its ch. 7 assumes a leader that senses obstacles): the 3-robot wedge
  on the straight line; at 25 s, with the leader at cruise near x = 52 m, a disc is
  published on its path 14 m ahead of its body, and taken away at 45 s. The leader slows
  and stops short of it by its margin (cfc_core.yielding), the followers stop behind
  it on their springs, and all drive on once the path is clear, the leader paced by
  its followers' lag (cfc_core.pacing) as they start again.
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
pacing: true
obstacles:
  - {x: 68.0, y: 0.0, radius: 1.0, appear: 25.0, vanish: 45.0}
