name: stall_straight
description: >-
  Beyond the seed: the 3-robot wedge on the straight line; f2 stalls at 25 s for 8 s
  (its commands are not applied: it brakes to rest, as on a command timeout) and then
  recovers. Without pacing (the seed's leader) the leader drives on:
  f2 falls far behind its place and chases it at full throttle.
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
pacing: false
faults:
  - {at: 25.0, vehicle: f2, stall: 8.0}
