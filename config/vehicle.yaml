# Parameters of every vehicle's dynamics node (cfc_vehicle_sim), as a ROS 2 parameter
# file: pass it with --ros-args --params-file config/vehicle.yaml. "/**" applies to every
# node; a block named after one node (e.g. /f1/vehicle_sim) overrides it for that vehicle.
# Units are SI. Sources: seed = the dissertation, Table 5-1; SPEC = shared/SPEC.md, sec. 2.
/**:
  ros__parameters:
    mass: 75.0                       # [kg] seed Table 5-1
    wheelbase: 1.0                   # [m] L, seed Table 5-1 ("length")
    max_throttle_force: 50.0         # [N] |f| <= 50, seed Table 5-1; negative f brakes
    max_speed: 5.0                   # [m/s] hard limit, seed Table 5-1
    friction_coefficient: 0.2        # [1/s] k_d, seed Table 5-1, viscous: k_d m V (SPEC)
    max_steering_angle: 0.5235987755982988  # [rad] 30 deg, SPEC (Fig. 5-1 has no number)
    max_steering_rate: 1.0           # [rad/s] SPEC: phi must be continuous
    body_width: 0.6                  # [m] W, SPEC: for Izz = m (L^2 + W^2) / 12
    body_overhang: 0.1               # [m] body beyond each axle (clearance; not in seed)
    yaw_inertia: 0.0                 # [kg m^2] 0 derives Izz from m, L and W (SPEC)
    allow_reverse: false             # braking stops the vehicle at rest (SPEC)
