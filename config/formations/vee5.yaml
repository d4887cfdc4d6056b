# Vee of 5 robots: the seed's ch. 6 experiments, constants of Table 5-3.
# Follow distance 5 m and follow angle 30 deg (not in the seed: SPEC section 4).
# Edges 1-L, 2-L, 1-2, 1-3, 2-4, 3-4 (Table 5-2); f3 and f4 stand on the rays of f1 and f2
# at twice the distance, their torsional springs on 1-3 and 2-4 (SPEC section 4).
name: vee5
description: "The seed's 5-robot vee (followers ahead of the leader, unstable like an inverted pendulum), constants of Table 5-3."
leader: leader
positions:  # desired positions in the leader's body frame [m]: x forward, y left
  leader: [0.000000, 0.000000]
  f1: [4.330127, 2.500000]
  f2: [4.330127, -2.500000]
  f3: [8.660254, 5.000000]
  f4: [8.660254, -5.000000]
edges:  # spring k [N/m] (eq. 4-29), damper c [N s/m] (eq. 4-41); DL from positions
  - {vehicles: [f1, leader], k: 2.0, c: 0.2}
  - {vehicles: [f2, leader], k: 2.0, c: 0.2}
  - {vehicles: [f1, f2], k: 2.0, c: 0.2}
  - {vehicles: [f3, f1], k: 2.0, c: 0.2}
  - {vehicles: [f4, f2], k: 2.0, c: 0.2}
  - {vehicles: [f3, f4], k: 2.0, c: 0.2}
torsional_springs:  # k_t [N m/rad] (eq. 4-30/4-31), turned with the leader's heading
  - {follower: f1, reference: leader, k_t: 6.0}
  - {follower: f2, reference: leader, k_t: 6.0}
  - {follower: f3, reference: f1, k_t: 6.0}
  - {follower: f4, reference: f2, k_t: 6.0}
