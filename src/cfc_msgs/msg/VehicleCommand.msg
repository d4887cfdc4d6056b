# A command to one front-steered vehicle (seed ch. 4: the two inputs of the tricycle model).
# Consumed by cfc_vehicle_sim, or by any real vehicle driver that replaces it.
# Values outside the vehicle's limits are clamped by the receiver; non-finite values are
# dropped and counted.

# Stamp: the sender's clock when the command was computed. frame_id: unused (may be empty).
std_msgs/Header header

# Throttle force along the vehicle's heading [N]. Negative values brake; braking never
# drives the vehicle backwards.
float64 throttle_force

# Front-wheel steering angle [rad]. Positive turns left (REP-103: z up).
float64 steering_angle
