# The 3-robot wedge with its followers crossed over: f1 behind on the right, f2 nearer
# on the left (not in the seed). Changing wedge3 into it makes the followers' paths
# cross: halfway, their desired places are 1.5 m apart in line, bodies 0.3 m apart.
name: wedge3_crossed
description: "wedge3 with f1 and f2 crossed over (f1 6 m behind on the right, f2 3 m behind on the left), constants of Table 5-2."
leader: leader
positions:  # desired positions in the leader's body frame [m]: x forward, y left
  leader: [0.0, 0.0]
  f1: [-6.0, -2.5]
  f2: [-3.0, 2.5]
edges:  # spring k [N/m] (eq. 4-29), damper c [N s/m] (eq. 4-41); DL from positions
  - {vehicles: [f1, leader], k: 1.0, c: 0.2}
  - {vehicles: [f2, leader], k: 1.0, c: 0.2}
  - {vehicles: [f1, f2], k: 1.0, c: 0.2}
torsional_springs:  # k_t [N m/rad] (eq. 4-30/4-31), turned with the leader's heading
  - {follower: f1, reference: leader, k_t: 3.0}
  - {follower: f2, reference: leader, k_t: 3.0}
