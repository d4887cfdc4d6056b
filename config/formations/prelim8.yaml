# Preliminary test 8 of the seed, Table 4-2 (with damping): a 3-robot wedge with
# k12 = 3, k1L = 1, k2L = 3, k_t = 3, c12 = 0.2, c1L = 0.2, c2L = 0.2.
# Follow distance 5 m and follow angle 30 deg (not in the seed: SPEC section 4).
name: prelim8
description: "Preliminary test 8 of the seed, Table 4-2 (with damping), 3-robot wedge."
leader: leader
positions:  # desired positions in the leader's body frame [m]: x forward, y left
  leader: [0.000000, 0.000000]
  f1: [-4.330127, 2.500000]
  f2: [-4.330127, -2.500000]
edges:  # spring k [N/m] (eq. 4-29), damper c [N s/m] (eq. 4-41); DL from positions
  - {vehicles: [f1, leader], k: 1.0, c: 0.2}
  - {vehicles: [f2, leader], k: 3.0, c: 0.2}
  - {vehicles: [f1, f2], k: 3.0, c: 0.2}
torsional_springs:  # k_t [N m/rad] (eq. 4-30/4-31), turned with the leader's heading
  - {follower: f1, reference: leader, k_t: 3.0}
  - {follower: f2, reference: leader, k_t: 3.0}
