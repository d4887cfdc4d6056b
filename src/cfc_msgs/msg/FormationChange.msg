# A formation change accepted by /formation/change (cfc_msgs/ChangeFormation), as the
# formation monitor hands it to every follower on /formation/transition (latched: every
# change of the run, transient local). The desired positions, lengths and torsional
# directions morph from the formation in force to this one by smoothstep over the
# transition time (SPEC section 9, cfc_core.formation_change).

# Stamp: the simulated time t_0 the change starts at. frame_id: unused.
std_msgs/Header header

# Name of the new formation.
string formation

# The new formation as a formation file's YAML (the schema of cfc_core.formation).
string document

# Transition time T [s], > 0: the change is done at t_0 + T.
float64 transition_time

# 1 for the run's first change, 2 for the next, ...
uint32 sequence
