"""
Republish a bag over DDS, like ``ros2 bag play``: recorded timing, QoS and payloads.

Messages go out as recorded (serialized CDR, no decoding) on publishers with the QoS
their publishers offered when they were recorded, at ``rate`` times the recorded pace;
with ``clock``, ``/clock`` carries the recorded log time before each message, so nodes
with ``use_sim_time`` follow the replay. Publishing starts once every replayed topic has
a subscriber, or after `MATCH_WAIT` seconds.
"""

import os
import time

from cfc_bag.bag import check_bag
from cfc_bag.msgdefs import message_class
from cfc_common.messages import clock_message
from cfc_common.node_main import flush
from cfc_common.teardown import bounded_teardown
from mcap.reader import make_reader
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

MATCH_WAIT = 5.0  # [s]
REPLAY_DEPTH = 100
_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE,
                'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'transient_local': DurabilityPolicy.TRANSIENT_LOCAL,
               'volatile': DurabilityPolicy.VOLATILE}


def recorded_qos(profiles):
    """Return the QoS to replay with, from the offered profiles of metadata.yaml."""
    if not profiles:
        return QoSProfile(depth=10)
    first = profiles[0]
    # A history of a second at 100 Hz, whatever the bag says (rosbag2 writes depth 0 for
    # what it saw on the graph): a slow subscriber of a reliable topic loses nothing.
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=max(int(first.get('depth', 10)), REPLAY_DEPTH),
                      reliability=_RELIABILITY.get(first.get('reliability'),
                                                   ReliabilityPolicy.RELIABLE),
                      durability=_DURABILITY.get(first.get('durability'),
                                                 DurabilityPolicy.VOLATILE))


def replay(folder, rate=1.0, clock=False, topics=None, context=None, start=0.0,
           duration=None):
    """
    Publish the bag in ``folder``; return topic -> messages sent.

    Only messages from ``start`` seconds after the bag's first message, for ``duration``
    seconds (default: to the end), like ``ros2 bag play --start-offset`` and
    ``--playback-duration``. A bag that is not a complete one raises
    `cfc_bag.bag.BagError` before any participant is made.
    """
    info = check_bag(folder).info  # the one reading of a bag's metadata.yaml (BagError)
    metadata = {t['topic_metadata']['name']: t['topic_metadata']
                for t in info['topics_with_message_count']}
    own_context = context is None
    if own_context:
        context = rclpy.Context()
        rclpy.init(context=context)
    node = rclpy.create_node('cfc_replay', context=context)
    publishers, sent = {}, {}
    clock_pub = node.create_publisher(Clock, '/clock', 10) if clock else None
    try:
        for name, meta in metadata.items():
            if (topics and name not in topics) or (clock and name == '/clock'):
                continue
            publishers[name] = node.create_publisher(
                message_class(meta['type']), name, recorded_qos(meta['offered_qos_profiles']))
            sent[name] = 0
        # Let subscribers match (a volatile topic drops what is sent before): until every
        # topic has one, for MATCH_WAIT seconds at most, then a moment more.
        deadline = time.monotonic() + MATCH_WAIT
        while time.monotonic() < deadline and any(
                publisher.get_subscription_count() == 0 for publisher in publishers.values()):
            time.sleep(0.05)
        time.sleep(0.5)
        first = info['starting_time']['nanoseconds_since_epoch']
        window_start = first + int(start * 1e9)
        window_end = None if duration is None else window_start + int(duration * 1e9)
        start_wall, start_log = time.monotonic(), None
        for file_name in info['relative_file_paths']:
            with open(os.path.join(folder, file_name), 'rb') as handle:
                for _, channel, message in make_reader(handle).iter_messages(
                        log_time_order=True):
                    publisher = publishers.get(channel.topic)
                    if publisher is None or message.log_time < window_start or (
                            window_end is not None and message.log_time >= window_end):
                        continue
                    if start_log is None:
                        start_log = message.log_time
                    due = start_wall + (message.log_time - start_log) * 1e-9 / rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    if clock_pub is not None:
                        clock_pub.publish(clock_message(message.log_time))
                    publisher.publish(message.data)
                    sent[channel.topic] += 1
    finally:
        with bounded_teardown():
            flush([node])  # reliable messages still on their way
            node.destroy_node()
            if own_context:
                rclpy.try_shutdown(context=context)
    return sent
