"""
What one message costs: build, publish and deliver, in one process, per message type.

    scripts/benchmark-messages [--count 3000] [--repeats 3]

For each candidate of a vehicle's per-step state message (and the other per-step
messages), a publisher and a subscriber in one process on the nodes' executor (the
EventsExecutor driven by ``spin_once``, `cfc_common.node_main`), reliable, depth 100,
on a ROS domain of its own with discovery on this machine. It prints the CPU time of
this process per message [us] (build + publish + take + callback), the best of
``--repeats``, and the serialized size, so the choice of the state message and of the
diagnostics' rate rests on figures. Not part of the test suite.
"""

import argparse
import os
import resource
import sys
import time

from cfc_bringup.domain import claim_domain


def _cpu():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def cases():
    """
    Return [(name, message class, build(), raw, read(message))].

    The builders the nodes publish with; ``raw`` subscriptions take the serialized
    bytes, and ``read`` is what the subscriber does with a message.
    """
    from cfc_common import messages
    from cfc_common.messages import PLAIN
    from cfc_common.conversions import odometry_of
    from cfc_common.odometry_wire import odometry_of_cdr, OdometryWriter
    from cfc_core.follower_core import FollowerStep
    from cfc_core.forces import EdgeForces, FollowerForces
    from cfc_core.vehicle_core import VehicleSample
    from cfc_msgs.msg import FormationForce, VehicleCommand, VehicleState
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry

    sample = VehicleSample(12_345_678_901, 1.25, -3.5, 0.7, 2.4, -0.1, 0.03, 0.5, 12.0,
                           11.5, 1.2, 10.3, False, 0)
    step = FollowerStep(10_000_000, 3.0, 0.2, FollowerForces(
        [EdgeForces(n, (1.0, -2.0), (0.5, 0.25), (-0.1, 3.0)) for n in ('leader', 'f2')],
        (4.5, -1.5)), 2.5, -0.3, 0, (), None, False, True)

    def pose():
        message = PoseStamped()
        message.header.stamp = messages.time_message(sample.t_ns)
        message.header.frame_id = 'map'
        message.pose.position.x, message.pose.position.y = sample.x, sample.y
        return message

    def odometry():
        return messages.odometry_message(sample, 'f1')

    def ignore(message):
        return None

    return [
        ('geometry_msgs/PoseStamped', PoseStamped, pose, False, ignore),
        ('nav_msgs/Odometry, read by odometry_of', Odometry, odometry, False, odometry_of),
        ('nav_msgs/Odometry, taken raw, read by odometry_of_cdr', Odometry, odometry, True,
         odometry_of_cdr),
        ('nav_msgs/Odometry, OdometryWriter bytes, taken raw (what the nodes do)', Odometry,
         lambda writer=OdometryWriter('f1'): writer(sample), True, odometry_of_cdr),
        ('cfc_msgs/VehicleState', VehicleState,
         lambda: messages.vehicle_state_message(sample, 'f1'), False, ignore),
        ('cfc_msgs/VehicleCommand', VehicleCommand,
         lambda: messages.command_message(sample.t_ns, 1.0, 0.1), False, ignore),
        ('cfc_msgs/VehicleCommand as bytes (what the nodes publish)', VehicleCommand,
         lambda: messages.serialized(messages.command_message(sample.t_ns, 1.0, 0.1, PLAIN)),
         False, ignore),
        ('cfc_msgs/FormationForce (2 edges)', FormationForce,
         lambda: messages.formation_force_message('f1', step), False, ignore),
        ('cfc_msgs/FormationForce (2 edges) as bytes (what the nodes publish)', FormationForce,
         lambda: messages.serialized(messages.formation_force_message('f1', step, PLAIN)),
         False, ignore),
    ]


def measure(count, repeats):
    """Return [(name, us per message, us to build, bytes)] for every case."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message

    rclpy.init()
    node = rclpy.create_node('bench_messages')
    executor = EventsExecutor()
    executor.add_node(node)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    results = []
    try:
        for index, (name, cls, build, raw, read) in enumerate(cases()):
            received = [0]

            def on_message(message, received=received, read=read):
                read(message)
                received[0] += 1

            topic = f'/bench/m{index}'
            publisher = node.create_publisher(cls, topic, qos)
            node.create_subscription(cls, topic, on_message, qos, raw=raw)
            deadline = time.monotonic() + 5.0
            while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            best = build_best = None
            for _ in range(repeats):
                start = _cpu()
                for _ in range(count):
                    build()
                build_cost = (_cpu() - start) / count
                received[0] = 0
                start = _cpu()
                for _ in range(count):
                    publisher.publish(build())
                    executor.spin_once(timeout_sec=0.0)
                while received[0] < count:
                    executor.spin_once(timeout_sec=0.01)
                cost = (_cpu() - start) / count
                best = cost if best is None else min(best, cost)
                build_best = build_cost if build_best is None else min(build_best, build_cost)
            sample = build()
            size = len(sample) if isinstance(sample, bytes) else len(serialize_message(sample))
            results.append((name, best * 1e6, build_best * 1e6, size))
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return results


def main():
    parser = argparse.ArgumentParser(prog='benchmark-messages',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--count', type=int, default=3000, help='messages per repeat')
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    if args.count < 1 or args.repeats < 1:
        parser.error('--count and --repeats must be >= 1')
    domain = claim_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain.domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    try:
        load = open('/proc/loadavg').read().split()[0]
        results = measure(args.count, args.repeats)
    finally:
        domain.release()
    print(f'load average before: {load}; {args.count} messages x {args.repeats}, best repeat')
    print('| message | us per message (build, publish, deliver) | us to build | bytes |')
    print('|---|---|---|---|')
    for name, cost, build, size in results:
        print(f'| {name} | {cost:.1f} | {build:.1f} | {size} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
