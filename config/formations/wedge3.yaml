# Wedge of 3 robots: the seed's ch. 6 experiments, constants of Table 5-2.
# Follow distance 5 m and follow angle 30 deg (not in the seed: SPEC section 4).
name: wedge3
description: "The seed's 3-robot wedge (followers behind the leader, like the geese of Fig. 6-1), constants of Table 5-2."
leader: leader
positions:  # desired positions in the leader's body frame [m]: x forward, y left
  leader: [0.000000, 0.000000]
  f1: [-4.330127, 2.500000]
  f2: [-4.330127, -2.500000]
edges:  # spring k [N/m] (eq. 4-29), damper c [N s/m] (eq. 4-41); DL from positions
  - {vehicles: [f1, leader], k: 1.0, c: 0.2}
  - {vehicles: [f2, leader], k: 1.0, c: 0.2}
  - {vehicles: [f1, f2], k: 1.0, c: 0.2}
torsional_springs:  # k_t [N m/rad] (eq. 4-30/4-31), turned with the leader's heading
  - {follower: f1, reference: leader, k_t: 3.0}
  - {follower: f2, reference: leader, k_t: 3.0}
