name: corner_racetrack
description: >-
  Beyond the seed (its ch. 7, SPEC section 9): the 3-robot wedge on the racetrack with
  an obstacle outside its first corner, where the outer follower swings wide. The
  follower is repelled from it, the shape gives way and recovers on the straight.
formation: formations/wedge3.yaml
trajectory: trajectories/racetrack.yaml
damping: true
cruise_speed: 2.5
time_limit: 240
obstacles:
  - {x: 78.0, y: 4.8, radius: 1.0}
