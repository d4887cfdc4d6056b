# One follower's controller diagnostics, published once per control step.

# Stamp: the control step's instant. frame_id: the world frame the vectors are in (map).
std_msgs/Header header

# Name of the follower these forces act on.
string vehicle

# Per edge of the follower, the forces of its spring, torsional spring and damper.
EdgeForce[] edges

# The repulsion of every obstacle within the sensing range (SPEC section 9); the
# resultant includes it.
ObstacleForce[] obstacles

# The repulsion of every other vehicle within the sensing range (README, "No two
# vehicles touch"); the resultant includes it.
VehicleForce[] vehicles

# Resultant force on the follower [N]: the sum over its edges (seed eq. 4-36, 4-40, 4-43),
# its obstacles and the other vehicles.
geometry_msgs/Vector3 resultant

# Speed the outer PI loop asks for [m/s] (seed eq. 4-41, the second one so numbered).
float64 desired_speed

# Heading the controller steers toward [rad], world frame, counter-clockwise from x.
float64 desired_heading

# Poses this follower dropped since it started: a value not finite, or a position beyond
# 1e6 m (not a vehicle on this planet's scale).
uint32 dropped_poses
