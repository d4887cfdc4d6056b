"""
The QoS of cfc's 100 Hz data topics (poses, odometry, states, commands, forces, energy).

Reliable, volatile, keep-last 100: one second of messages at 100 Hz stays in the
publisher's history, so a subscriber (the recorder above all) that is starved of CPU for
a moment still receives every message. With a depth of 10 the 5-robot soak lost 0.7 %
of the messages to the recorder on 2 cores.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
