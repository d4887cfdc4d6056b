# The repulsion of one obstacle on a follower (SPEC section 9, Khatib's potential field
# on the body clearance d): k_o (1/d - 1/d_0) / d^2, capped below d_min, zero beyond the
# sensing range d_0. Only obstacles within the sensing range are listed.

# Index of the obstacle in the run's /obstacles (cfc_msgs/ObstacleArray).
uint32 obstacle

# Clearance between the follower's body and the obstacle [m]; negative when they overlap.
float64 clearance

# The repulsive force on the follower, world frame (map) [N]; z is always 0.
geometry_msgs/Vector3 force
