name: gate_straight
description: >-
  Beyond the seed (its ch. 7, SPEC section 9): the 3-robot wedge on the straight line
  through a gate 4.8 m wide, narrower than the formation (5.6 m across the followers'
  bodies). The followers are repelled by the gate's posts, squeeze through behind the
  leader and recover the shape.
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
obstacles:
  - {x: 60.0, y: 3.4, radius: 1.0}
  - {x: 60.0, y: -3.4, radius: 1.0}
