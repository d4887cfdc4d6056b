# The forces one edge of the formation graph puts on a follower (SPEC section 4).
# All vectors are in the world frame (map) [N]; z is always 0.

# Name of the neighbouring vehicle at the other end of the edge (e.g. "leader", "f2").
string neighbour

# Linear spring, seed eq. 4-29: k (|L| - DL) L_hat.
geometry_msgs/Vector3 linear_spring

# Torsional spring, seed eq. 4-30/4-31: k_t dtheta / |L| (k_hat x L_hat). Zero when the
# edge carries no torsional spring.
geometry_msgs/Vector3 torsional_spring

# Damper along L_hat with the dissipative sign: c d|L|/dt L_hat (SPEC section 4).
geometry_msgs/Vector3 damper
