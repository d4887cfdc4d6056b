# A circular obstacle in the map frame (SPEC section 9): a disc the followers are
# repelled from (cfc_core.obstacles).

# Centre of the disc [m]; z is always 0.
geometry_msgs/Point center

# Radius of the disc [m], > 0.
float64 radius
