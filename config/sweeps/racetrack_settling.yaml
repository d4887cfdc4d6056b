# Does the 3-robot wedge settle between the racetrack's corners? (issue 27, README
# "The racetrack: a shape that never settles between corners"). The seed leaves open the
# follow distance (5 m) and the gains; the torsional spring's tangential stiffness is
# k_t / |L|^2 = 0.12 N/m against k = 1 N/m along the edges. Varied: the follow distance
# (every place scaled: 3, 5 and 7.5 m), k_t (the seed's 3 N m/rad, 10 and 30) and the
# leader's cruise speed (1.5 and 2.5 m/s). 18 runs on the direct engine, a few minutes.
#
#   scripts/cfc-sweep config/sweeps/racetrack_settling.yaml --output runs/racetrack_settling
experiment: ../experiments/wedge3_racetrack.yaml
vary:
  formation.scale: [0.6, 1.0, 1.5]
  formation.k_t: [3.0, 10.0, 30.0]
  cruise_speed: [1.5, 2.5]
seeds: 1
engine: direct
metrics: [held_fraction_after_corner, corners_recovered, corner_recovery_median,
          corner_peak_mean, follow_angle_error_rms_cruise, min_body_clearance]
