# Vee of 3 robots with the WEDGE's constants (Table 5-2: k = 1.0, k_t = 3.0, c = 0.2)
# instead of its own (Table 5-3: k = 2.0, k_t = 6.0, c = 0.2). Not one of the seed's
# runs: it tests the seed's claim that "the system of robots could not maintain a vee
# formation using the spring values that were used for the wedge formation" (ch. 6,
# Potential Energy). scripts/cfc-matrix runs it beside vee3.yaml.
# Places as in vee3.yaml: follow distance 5 m, follow angle 30 deg (SPEC section 4).
name: vee3_wedge_constants
description: "The 3-robot vee of vee3.yaml with the wedge's constants of Table 5-2 (a control run for the seed's claim that the vee needs the stiffer Table 5-3)."
leader: leader
positions:  # desired positions in the leader's body frame [m]: x forward, y left
  leader: [0.000000, 0.000000]
  f1: [4.330127, 2.500000]
  f2: [4.330127, -2.500000]
edges:  # spring k [N/m] (eq. 4-29), damper c [N s/m] (eq. 4-41); DL from positions
  - {vehicles: [f1, leader], k: 1.0, c: 0.2}
  - {vehicles: [f2, leader], k: 1.0, c: 0.2}
  - {vehicles: [f1, f2], k: 1.0, c: 0.2}
torsional_springs:  # k_t [N m/rad] (eq. 4-30/4-31), turned with the leader's heading
  - {follower: f1, reference: leader, k_t: 3.0}
  - {follower: f2, reference: leader, k_t: 3.0}
