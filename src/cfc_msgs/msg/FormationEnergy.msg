# The formation's stored energy and its per-edge state, published by cfc_monitor.

# Stamp: the instant of the poses the energy was computed from. frame_id: unused.
std_msgs/Header header

# Linear-spring potential energy, seed eq. 4-42: sum over edges of 1/2 k (DL - |L|)^2 [J].
float64 potential_energy

# Torsional-spring energy, sum of 1/2 k_t dtheta^2 [J], kept apart from the seed's sum.
float64 torsional_energy

# The followers' obstacle repulsion potential, sum of 1/2 k_o (1/d - 1/d_0)^2 over the
# obstacles in sensing range [J] (SPEC section 9), also kept apart from the seed's sum.
float64 obstacle_energy

# The followers' repulsion potential from the other vehicles' bodies, 1/2 k_v (1/d - 1/d_0)^2
# over every pair within sensing range that holds a follower, counted once [J] (README,
# "No two vehicles touch"), also kept apart from the seed's sum.
float64 vehicle_energy

# One entry per edge of the formation graph, in the order of the formation file.
EdgeState[] edges

# Poses the monitor dropped since it started: a value not finite, or a position beyond 1e6 m.
uint32 dropped_poses
