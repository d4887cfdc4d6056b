# A harder variant of seed experiment 2 (config/trajectories/racetrack.yaml): the same
# circuit with square corners. A quarter circle at R_min swings the followers' places
# round the leader faster than they can follow: the inner follower of a wedge passes
# within a metre of the leader, and 5-robot formations are torn apart (README).
# Format: config/trajectories/README.md. Coordinates [m] in the map frame.
#
# Every arc of a generated path has the minimum turning radius R_min = L / tan(phi_max)
# (1.732 m for the default vehicle), so how sharp a turn is shows in its sweep:
# - four corners of about 90 degrees (after waypoints 2, 3, 9 and 10; sweeps 89.5, 82.7,
#   86.9 and 81.8 degrees) that need the full steering angle for a quarter circle;
# - a gentle curve along the top (waypoints 4 to 8), 14 to 25 degrees of heading change
#   at each waypoint.
# The arc of a turn starts at its waypoint and bulges outside the corner (the path
# passes through every waypoint). The circuit is driven counter-clockwise and ends 6 m
# short of the start on the same line, so the start and the end do not overlap.
# Length 247.4 m: about 134 s at a 2.5 m/s cruise with the default speed profile, which
# slows to 1.3 m/s in the arcs (test/test_tracking.py).
name: racetrack_sharp
description: >-
  A harder variant of seed experiment 2: the racetrack with four 90-degree corners at
  the minimum turning radius and a gentle curve, 247 m.
frame_id: map
waypoints:
  - [0.0, 0.0]      # 1: start, heading +x
  - [70.0, 0.0]     # 2: end of the main straight; sharp left corner
  - [72.0, 32.0]    # 3: end of the back straight; sharp left corner
  - [54.0, 36.0]    # 4: gentle curve begins (a slight right)
  - [40.0, 42.0]    # 5: gentle left
  - [26.0, 44.0]    # 6: gentle left, the top of the curve
  - [12.0, 41.0]    # 7: gentle left
  - [0.0, 35.0]     # 8: gentle right, out of the curve
  - [-20.0, 34.0]   # 9: sharp left corner, down the west straight
  - [-22.0, 4.0]    # 10: sharp left corner, back toward the start line
  - [-6.0, 0.0]     # 11: stop, 6 m before the start
