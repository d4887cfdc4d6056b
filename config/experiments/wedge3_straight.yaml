# The seed's experiment 1: a 3-robot wedge on the straight line, Table 5-2, with damping.
name: wedge3_straight
description: "3-robot wedge on the straight line, with damping (seed ch. 6, Table 5-2)."
formation: formations/wedge3.yaml
trajectory: trajectories/straight.yaml
damping: true
cruise_speed: 2.5
time_limit: 120
