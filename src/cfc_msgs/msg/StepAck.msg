# A node's acknowledgement that it has finished one lockstep simulation step
# (cfc_bringup.lockstep_clock): its inputs of that instant were taken and its outputs
# published. The lockstep clock publishes the next /clock only when every participant
# has acknowledged the current one. Topic: /_lockstep/ack (hidden, not recorded).

# The step's instant: the /clock time being acknowledged [s, ns].
builtin_interfaces/Time stamp

# Fully qualified name of the acknowledging node, e.g. /f1/vehicle_sim.
string node
