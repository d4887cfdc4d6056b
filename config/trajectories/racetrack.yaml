# Seed experiment 2 (dissertation ch. 6): a racetrack with straights, gentle curves and
# turns "just at the physical limits" of the vehicle.
# Format: config/trajectories/README.md. Coordinates [m] in the map frame.
#
# Every arc of a generated path has the minimum turning radius R_min = L / tan(phi_max)
# (1.732 m for the default vehicle): each turn is driven at full steering. Each of the
# four corners of the circuit is two such turns of about 45 degrees, 8 to 10 m apart
# (waypoints 2-3, 4-5, 11-12, 13-14); the gentle curve along the top (waypoints 6 to
# 10) turns 14 to 25 degrees at each waypoint. A square corner, a quarter circle at
# R_min, swings the followers' places round the leader faster than they can follow
# (racetrack_sharp.yaml holds that variant).
# The circuit is driven counter-clockwise and ends 6 m short of the start on the same
# line. Length 237 m: about 130 s at a 2.5 m/s cruise with the default speed profile,
# which slows to 1.3 m/s in the arcs.
name: racetrack
description: >-
  Seed experiment 2: a counter-clockwise circuit with straights, eight turns at the
  minimum turning radius and a gentle curve, 237 m.
frame_id: map
waypoints:
  - [0.0, 0.0]      # 1: start, heading +x
  - [64.0, 0.0]     # 2: end of the main straight; first half of a corner
  - [72.0, 6.0]     # 3: second half of the corner, up the east straight
  - [73.0, 28.0]    # 4: first half of a corner
  - [66.0, 34.0]    # 5: second half of the corner, into the gentle curve
  - [54.0, 36.0]    # 6: gentle curve
  - [40.0, 42.0]    # 7: gentle left
  - [26.0, 44.0]    # 8: the top of the curve
  - [12.0, 41.0]    # 9: gentle left
  - [0.0, 35.0]     # 10: gentle right, out of the curve
  - [-14.0, 34.0]   # 11: first half of a corner
  - [-21.0, 28.0]   # 12: second half of the corner, down the west straight
  - [-22.0, 9.0]    # 13: first half of a corner
  - [-16.0, 2.0]    # 14: second half of the corner, back toward the start line
  - [-6.0, 0.0]     # 15: stop, 6 m before the start
