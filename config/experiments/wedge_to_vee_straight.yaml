name: wedge_to_vee_straight
description: >-
  Beyond the seed (SPEC section 9): the 3-robot wedge on the straight line changes into
  the vee while driving. From 25 s the followers' desired places, free lengths and
  torsional references morph by smoothstep over 10 s; the followers overtake the
  leader and hold the vee (with the vee's own constants, Table 5-3) to the end.
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
changes:
  - {at: 25.0, formation: vee3, transition: 10.0}
