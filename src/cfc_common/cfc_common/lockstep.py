"""
What a node needs to take part in a lockstep run: topic names, QoS, the acknowledgement.

The design of lockstep is in `cfc_bringup.lockstep_clock`; the bookkeeping is the
ROS-free `cfc_core.step_barrier`. Only the nodes whose acknowledgement tells the clock
something it cannot know otherwise send one: the monitor (its energy at an instant
needs every vehicle's state of that instant) and the recorder (how far it has
recorded).
"""

from cfc_msgs.msg import StepAck

from . import qos_profiles as profiles
from .messages import PLAIN, serialized, step_ack
from .qos import ros_qos
from .ros_parameters import declare_value

ACK_TOPIC = '/_lockstep/ack'
START_SERVICE = '/lockstep_clock/start'
STEP = 0.01  # [s]
# Reliable: a lost /clock would stall the run until the resend. Compatible with the best
# effort subscription of rclpy's TimeSource.
CLOCK_QOS = ros_qos(profiles.CLOCK)
# Transient-local: an acknowledgement sent before the clock's subscription matched its
# publisher (each pair of processes discovers the other in its own time) still arrives.
ACK_QOS = ros_qos(profiles.ACK)


class Acknowledger:
    """Publishes a node's `StepAck` for each step it has finished (as bytes)."""

    def __init__(self, node):
        self.name = node.get_fully_qualified_name()
        self._publisher = node.create_publisher(StepAck, ACK_TOPIC, ACK_QOS)

    def ack(self, t_ns):
        """Acknowledge the step at ``t_ns`` [ns]."""
        self._publisher.publish(serialized(step_ack(t_ns, self.name, PLAIN)))


def declare_lockstep(node):
    """
    Declare the ``lockstep`` parameter and return its value.

    A node in lockstep takes each step's instant from the stamps of its inputs, so it
    needs no ``use_sim_time`` (which would make rclpy subscribe it to ``/clock``).
    """
    return declare_value(
        node, 'lockstep', False,
        'Take part in a lockstep simulation (cfc_bringup.lockstep_clock): wait for '
        "each step's inputs, time from their stamps.")
