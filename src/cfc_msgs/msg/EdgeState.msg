# The state of one edge of the formation graph (SPEC section 6).

# Name of the vehicle at the edge's first end (L_ab points from it to vehicle_b).
string vehicle_a

# Name of the vehicle at the edge's second end.
string vehicle_b

# Current distance between the two vehicles' reference points [m].
float64 length

# Desired (free) length of the edge's linear spring [m].
float64 desired_length

# Free-length error DL - |L| [m]: positive when the edge is compressed.
float64 free_length_error

# Potential energy stored in the edge's linear spring, 1/2 k (DL - |L|)^2 [J].
float64 potential_energy
