# Seed experiment 1 (dissertation ch. 6): the "simple case", a straight line.
# Format: config/trajectories/README.md. Coordinates [m] in the map frame.
#
# One straight segment, 150 m along +x from the origin: the leader ramps up from rest,
# cruises at 2.5 m/s and brakes to a stop at the far end, about 60 s + ramp-up and stop
# (about 68 s in the closed-loop test, test/test_tracking.py): time for the formation
# to settle at cruise and be measured.
name: straight
description: >-
  Seed experiment 1: a 150 m straight line, the simple case that shows the formation
  holds its shape while the leader accelerates, cruises and stops.
frame_id: map
waypoints:
  - [0.0, 0.0]      # 1: start, the leader at rest, heading +x
  - [150.0, 0.0]    # 2: end, the leader stops here
