# The main job of the README: the seed's experiment 2 (racetrack) with a 3-robot wedge,
# Table 5-2 constants, dampers on. scripts/cfc-run runs it; results in runs/<name>/.
name: wedge3_racetrack
description: "3-robot wedge on the racetrack, with damping (seed ch. 6, Table 5-2)."
formation: formations/wedge3.yaml
trajectory: trajectories/racetrack.yaml
vehicle: vehicle.yaml
damping: true
cruise_speed: 2.5        # [m/s] leader cruise, below the terminal speed 3.33 m/s
time_limit: 240          # [s] simulated; the leader needs about 135 s
