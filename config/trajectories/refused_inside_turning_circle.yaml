# A waypoint file that must be REFUSED: it is well formed, but waypoint 3 cannot be
# reached. Used by test/test_path.py to check the error.
# Format: config/trajectories/README.md. Coordinates [m] in the map frame.
#
# The leader arrives at waypoint 2 heading +x. The turn there is a left arc of
# R_min = 1.732 m (default vehicle) centred at (30, 1.732). Waypoint 3 is only 1.24 m
# from that centre, inside the turning circle: no arc of the vehicle's radius ends
# pointing at it, and the seed says "that part of the path cannot be generated".
# Loading the path fails with:
#   .../refused_inside_turning_circle.yaml: waypoint 3 (31.0, 1.0) lies inside the
#   turning circle (R = 1.732 m) of the turn at waypoint 2; that part of the path
#   cannot be generated
name: refused_inside_turning_circle
description: >-
  Refused on purpose: waypoint 3 lies inside the turning circle of the turn at
  waypoint 2 (a corner cut tighter than the vehicle can steer).
frame_id: map
waypoints:
  - [0.0, 0.0]      # 1
  - [30.0, 0.0]     # 2: the turn toward waypoint 3 starts here
  - [31.0, 1.0]     # 3: 1.24 m from the turn's centre, less than R_min
  - [31.0, 20.0]    # 4
  - [0.0, 20.0]     # 5
