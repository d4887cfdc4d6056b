# What nav_msgs/Odometry cannot carry about a front-steered vehicle (SPEC section 2).
# Published by cfc_vehicle_sim beside its Odometry, with the same stamp.

# Stamp: the simulated instant of this state. frame_id: the vehicle's body frame,
# <name>/base_link (the centre of the rear axle).
std_msgs/Header header

# Speed of the rear-axle centre along the heading [m/s]; >= 0 unless reverse is enabled.
float64 speed

# Front-wheel steering angle actually reached [rad], positive left; it follows the
# command at the steering-rate limit.
float64 steering_angle

# Rate of change of the steering angle during the last step [rad/s].
float64 steering_rate

# Throttle force the last command asked for [N], before saturation.
float64 commanded_throttle_force

# Throttle force applied after saturation and the timeout rule [N].
float64 throttle_force

# Friction force opposing the motion [N] (viscous: k_d * m * V).
float64 friction_force

# Generalised mass M(phi) = m + m tan^2(phi)/4 + Izz tan^2(phi)/L^2 [kg] (seed eq. 4-14).
float64 generalized_mass

# True while no valid command arrived within the command timeout: the vehicle brakes to rest.
bool command_timed_out

# Commands dropped since start because a field was not finite.
uint32 dropped_commands
