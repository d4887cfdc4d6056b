"""
The QoS profiles of cfc's topics as plain values, free of ROS (no rclpy).

`cfc_common.qos` and `cfc_common.lockstep` make rclpy's QoSProfile of each
(`cfc_common.qos.ros_qos`); the direct engine, which writes a bag's offered QoS without a
middleware, reads these (`cfc_bag.bag.qos_to_dict` takes either). The numbers are rmw's
(rmw/types.h), which rclpy's policy enums carry too.
"""

from dataclasses import dataclass

KEEP_LAST = 1
RELIABLE = 1
TRANSIENT_LOCAL, VOLATILE = 1, 2
SYSTEM_DEFAULT = 0


@dataclass(frozen=True)
class Profile:
    """A QoS profile: history, depth, reliability, durability; the rest left at default."""

    depth: int
    durability: int
    reliability: int = RELIABLE
    history: int = KEEP_LAST
    deadline: int = 0  # [ns], 0: the default (none)
    lifespan: int = 0  # [ns]
    liveliness: int = SYSTEM_DEFAULT
    liveliness_lease_duration: int = 0  # [ns]
    avoid_ros_namespace_conventions: bool = False


# The 100 Hz data topics (`cfc_common.qos`): one second of history.
DATA = Profile(depth=100, durability=VOLATILE)
LOCKSTEP_DATA = Profile(depth=100, durability=TRANSIENT_LOCAL)
# Latched: the path, published once, reaches every subscriber that joins later.
LATCHED = Profile(depth=1, durability=TRANSIENT_LOCAL)
# Formation changes: latched too, and every one of a run kept, in order.
CHANGES = Profile(depth=100, durability=TRANSIENT_LOCAL)
# Obstacle sets: likewise (each applies from its stamp: `cfc_core.obstacles`).
OBSTACLES = Profile(depth=100, durability=TRANSIENT_LOCAL)
# /tf_static as tf2_ros has it: each broadcaster latches its transforms (depth 1: one
# message of them all), a listener keeps up to 100 publishers' messages.
TF_STATIC = Profile(depth=1, durability=TRANSIENT_LOCAL)
TF_STATIC_LISTENER = Profile(depth=100, durability=TRANSIENT_LOCAL)
# Markers: for viewers, at 10 Hz.
MARKER = Profile(depth=10, durability=VOLATILE)
# /clock in lockstep (`cfc_common.lockstep`): reliable, volatile.
CLOCK = Profile(depth=10, durability=VOLATILE)
# Lockstep acknowledgements: transient-local, so one sent before the match arrives.
ACK = Profile(depth=100, durability=TRANSIENT_LOCAL)
