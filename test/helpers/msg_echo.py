"""
Publish or receive one sample of every message type of a package, across processes.

    python -m helpers.msg_echo pub cfc_msgs     publish a filled sample of each type
    python -m helpers.msg_echo sub cfc_msgs     print what arrives as one JSON object

Both sides use reliable, transient-local QoS, so the order in which they start does not
matter. The publisher stays up until its standard input closes.
"""

import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from .ros_messages import fill_sample, message_types, to_plain

QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


def topic_of(message_type):
    return '/msg_echo/' + message_type.__name__


def publish(package):
    node = rclpy.create_node('msg_echo_pub')
    publishers = []
    for seed, message_type in enumerate(message_types(package + '.msg'), start=1):
        publisher = node.create_publisher(message_type, topic_of(message_type), QOS)
        publisher.publish(fill_sample(message_type(), seed))
        publishers.append(publisher)
    print('PUBLISHED', flush=True)
    sys.stdin.read()
    node.destroy_node()


def subscribe(package, timeout):
    node = rclpy.create_node('msg_echo_sub')
    received = {}
    types = message_types(package + '.msg')
    for message_type in types:
        def store(message, name=message_type.__name__):
            received[name] = to_plain(message)
        node.create_subscription(message_type, topic_of(message_type), store, QOS)
    deadline = time.monotonic() + timeout
    while len(received) < len(types) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(received), flush=True)
    node.destroy_node()
    return 0 if len(received) == len(types) else 1


def main():
    mode, package = sys.argv[1], sys.argv[2]
    rclpy.init()
    try:
        if mode == 'pub':
            publish(package)
            return 0
        return subscribe(package, timeout=float(sys.argv[3]) if len(sys.argv) > 3 else 30.0)
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
