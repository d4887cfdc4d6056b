name: stall_paced_straight
description: >-
  Beyond the seed: the 3-robot wedge on the straight line; f2 stalls at 25 s for 8 s
  (its commands are not applied: it brakes to rest, as on a command timeout) and then
  recovers. With pacing the leader slows while f2 lags and stops
  while it lags 4 m or more: the formation waits for it, and drives on as it catches up.
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
pacing: true
faults:
  - {at: 25.0, vehicle: f2, stall: 8.0}
