"""
The recorder: every topic on the ROS graph into one rosbag2 MCAP bag (`bag.BagWriter`).

Like ``ros2 bag record --all``: topics are discovered every ``discovery_period`` and
recorded from the moment they appear, with a raw subscription whose QoS matches what
the publishers offer (reliable only if all of them are, transient-local only if all of
them are, so a latched path recorded late still arrives). Payloads are written as
received (CDR); the log time is the node's clock at reception (the simulation's with
``use_sim_time``), the publish time the source timestamp. Hidden topics (a name part
that starts with ``_``, such as ``/_lockstep/ack``) are left out, as ``--all`` does.

With the ``lockstep`` parameter the recorder is a lagging participant of a lockstep run
(`cfc_common.lockstep`): after writing each ``/clock`` it acknowledges that step,
so the clock never runs so far ahead that the recorder's histories overflow.
"""

import struct

from builtin_interfaces.msg import Time
from cfc_common.lockstep import Acknowledger
from cfc_common.topics import CLOCK_TOPIC
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .bag import qos_to_dict
from .msgdefs import message_class

NODE_NAME = 'cfc_recorder'


def adapted_qos(profiles, depth=100):
    """Return the subscription QoS that matches every offered profile, as rosbag2 does."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def is_hidden(topic):
    """Return True for a hidden topic: one with a name part that starts with ``_``."""
    return any(part.startswith('_') for part in topic.split('/'))


def clock_stamp(data):
    """Return the time of a serialized rosgraph_msgs/Clock (CDR) as builtin_interfaces/Time."""
    order = '<' if data[1] & 1 else '>'  # encapsulation: CDR_LE = 0x0001, CDR_BE = 0x0000
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return Time(sec=sec, nanosec=nanosec)


class Recorder(Node):
    """Subscribes to every topic that has a publisher and writes it to ``writer``."""

    def __init__(self, writer, discovery_period=0.2, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.writer = writer
        self.subscriptions_by_topic = {}
        self.skipped = set()
        self.sequences = {}  # topic -> [first, last] publication sequence number seen
        self.multi_publisher = set()
        self.declare_parameter('lockstep', False)
        self.lockstep = Acknowledger(self) if self.get_parameter('lockstep').value else None
        self.discover()
        # Discovery runs on wall time even with use_sim_time: topics appear before /clock.
        self.create_timer(discovery_period, self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or topic in self.skipped:
                continue
            if is_hidden(topic):
                self.skipped.add(topic)
                continue
            if len(types) != 1:
                self.get_logger().warning(f'not recording {topic}: it has several types '
                                          f'({", ".join(types)})')
                self.skipped.add(topic)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            if len(publishers) > 1:
                self.multi_publisher.add(topic)
            type_name = types[0]
            try:
                cls = message_class(type_name)
                entry = self.writer.add_topic(
                    topic, type_name, [qos_to_dict(p.qos_profile) for p in publishers],
                    str(publishers[0].topic_type_hash))
            except (ImportError, AttributeError, LookupError, ValueError) as error:
                self.get_logger().error(f'not recording {topic}: {error}')
                self.skipped.add(topic)
                continue
            self.subscriptions_by_topic[topic] = self.create_subscription(
                cls, topic, self._callback(entry), adapted_qos(
                    [p.qos_profile for p in publishers]), raw=True)
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def _callback(self, entry):
        clock = self.get_clock()
        writer = self.writer
        sequence = self.sequences.setdefault(entry.name, [None, None])
        acknowledge = self.lockstep is not None and entry.name == CLOCK_TOPIC

        def on_message(data, info):
            writer.write(entry, data, clock.now().nanoseconds, info['source_timestamp'])
            if acknowledge:
                self.lockstep.ack(clock_stamp(data))
            number = info['publication_sequence_number']
            if number is not None:
                if sequence[0] is None or number < sequence[0]:
                    sequence[0] = number
                if sequence[1] is None or number > sequence[1]:
                    sequence[1] = number
        return on_message

    def completeness(self):
        """
        Return topic -> {received, sent, completeness} for single-publisher topics.

        ``sent`` counts what the publisher sent from the first message the recorder got
        to the last, from the DDS publication sequence numbers, so a gap is a message
        the recorder lost. Topics with several publishers when they were found
        interleave their numbers and are left out.
        """
        result = {}
        for topic, (first, last) in self.sequences.items():
            if first is None or topic in self.multi_publisher:
                continue
            received = self.writer.topics[topic].count
            sent = last - first + 1
            result[topic] = {'received': received, 'sent': sent,
                             'completeness': received / sent}
        return result
