"""
The QoS of cfc's 100 Hz data topics (poses, odometry, states, commands, forces, energy).

Reliable, volatile, keep-last 100: one second of messages at 100 Hz stays in the
publisher's history, so a subscriber (the recorder above all) that is starved of CPU for
a moment still receives every message. With a depth of 10 the 5-robot soak lost 0.7 %
of the messages to the recorder on 2 cores.

In lockstep (`cfc_common.lockstep`) the same topics are also transient-local, on
both sides (`data_qos`): a step waits for its inputs, so a message sent before its
subscriber had matched, which a volatile topic drops, would stall the run at its first
step; transient-local hands it to the late subscriber.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import qos_profiles as profiles


def ros_qos(profile):
    """Return rclpy's QoSProfile of a `qos_profiles.Profile`."""
    return QoSProfile(history=HistoryPolicy(profile.history), depth=profile.depth,
                      reliability=ReliabilityPolicy(profile.reliability),
                      durability=DurabilityPolicy(profile.durability))


DATA_QOS = ros_qos(profiles.DATA)
LOCKSTEP_DATA_QOS = ros_qos(profiles.LOCKSTEP_DATA)


def data_qos(lockstep, realtime=DATA_QOS):
    """Return the QoS of a data topic: ``realtime``, or the transient-local one in lockstep."""
    return LOCKSTEP_DATA_QOS if lockstep else realtime


# Latched: the path, published once, reaches every subscriber that joins later.
LATCHED_QOS = ros_qos(profiles.LATCHED)
# Formation changes: latched too, and every one of a run kept, so that a late subscriber
# learns them all, in order.
CHANGES_QOS = ros_qos(profiles.CHANGES)
# Obstacle sets: latched, every set of a run kept (a set applies from its stamp, so a
# later one published early must not push out the one in force).
OBSTACLES_QOS = ros_qos(profiles.OBSTACLES)
# map -> <v>/odom on /tf_static: tf2_ros's static broadcaster and listener.
TF_STATIC_QOS = ros_qos(profiles.TF_STATIC)
TF_STATIC_LISTENER_QOS = ros_qos(profiles.TF_STATIC_LISTENER)
# Markers: for viewers, at 10 Hz; a late one loses nothing that matters. In lockstep
# they are recorded like the data topics (`data_qos`): the same in every run.
MARKER_QOS = ros_qos(profiles.MARKER)
