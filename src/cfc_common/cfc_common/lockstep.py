"""
What a node needs to take part in a lockstep run: topic names, QoS, the acknowledgement.

The design of lockstep is in `cfc_bringup.lockstep_clock`; the bookkeeping is the
ROS-free `cfc_core.step_barrier`.
"""

from cfc_msgs.msg import StepAck
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .ros_parameters import declare_value

ACK_TOPIC = '/_lockstep/ack'
START_SERVICE = '/lockstep_clock/start'
STEP = 0.01  # [s]
# Reliable: a lost /clock would stall the run until the resend. Compatible with the best
# effort subscription of rclpy's TimeSource.
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
# Transient-local: an acknowledgement sent before the clock's subscription matched its
# publisher (each pair of processes discovers the other in its own time) still arrives.
ACK_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST)


class Acknowledger:
    """Publishes a node's `StepAck` for each step it has finished."""

    def __init__(self, node):
        self.name = node.get_fully_qualified_name()
        self._publisher = node.create_publisher(StepAck, ACK_TOPIC, ACK_QOS)

    def ack(self, stamp):
        """Acknowledge the step at ``stamp`` (builtin_interfaces/Time)."""
        self._publisher.publish(StepAck(stamp=stamp, node=self.name))


def declare_lockstep(node):
    """
    Declare the ``lockstep`` parameter; return an `Acknowledger` if it is true, else None.

    A node in lockstep must also run with ``use_sim_time``: it is refused otherwise.
    """
    enabled = declare_value(
        node, 'lockstep', False,
        'Take part in a lockstep simulation (cfc_common.lockstep): wait for the '
        "step's inputs, acknowledge each step on /_lockstep/ack. Needs use_sim_time.")
    if not enabled:
        return None
    if not node.get_parameter('use_sim_time').value:
        raise ValueError('lockstep needs use_sim_time:=true')
    return Acknowledger(node)
