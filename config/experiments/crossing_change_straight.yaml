name: crossing_change_straight
description: >-
  Beyond the seed: the 3-robot wedge on the straight line changes into wedge3_crossed
  from 15 s over 10 s, so the followers' paths cross (halfway their desired places are
  1.5 m apart in line). The springs alone let their bodies touch; the vehicles'
  repulsion keeps them apart (README, "No two vehicles touch").
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 40
changes:
  - {at: 15.0, formation: wedge3_crossed, transition: 10.0}
