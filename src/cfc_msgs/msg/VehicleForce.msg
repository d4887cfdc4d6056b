# The repulsion of another vehicle's body on a follower (README, "No two vehicles touch"):
# the capped field of ObstacleForce on the clearance d between the two bodies,
# k_v (1/d - 1/d_0) / d^2, capped below d_min, zero beyond the sensing range d_0. Only
# vehicles within the sensing range are listed.

# Name of the other vehicle (its namespace).
string vehicle

# Clearance between the follower's body and the other's [m]; negative when they overlap.
float64 clearance

# The repulsive force on the follower, world frame (map) [N]; z is always 0.
geometry_msgs/Vector3 force
