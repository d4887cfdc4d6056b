# How far the leader has come along its path (cfc_leader).

# Stamp: the instant of the leader pose this progress was computed from. frame_id: map.
std_msgs/Header header

# Arc length of the closest point of the path to the leader [m].
float64 arc_length

# Total length of the path [m].
float64 path_length

# arc_length / path_length, in [0, 1].
float64 fraction

# Distance from the path, positive when the leader is left of it [m].
float64 cross_track_error

# True once the leader has stopped at the last waypoint.
bool done

# Whether the leader drives below its speed profile for its formation: a follower lags
# behind its place (pacing on: cfc_core.pacing).
bool paced

# The obstacle (its index on /obstacles) the leader slows or waits for on its path
# (cfc_core.yielding); -1 for none.
int32 yielding_to
