"""Wait, from the test's process, until a running experiment's topic shows enough stamps."""

import contextlib
import os
import time

from cfc_common.teardown import bounded_teardown
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data


@contextlib.contextmanager
def _udp_only():
    """Make new participants of this process use UDP only: no memory shared with a run."""
    saved = os.environ.get('FASTDDS_BUILTIN_TRANSPORTS')
    os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop('FASTDDS_BUILTIN_TRANSPORTS', None)
        else:
            os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = saved


def wait_for_odometry_span(domain_id, topic, seconds, timeout=60.0):
    """
    Spin a probe on ``domain_id`` until ``topic``'s stamps span ``seconds``; return the span.

    The span is measured on the messages' header stamps (the run's clock), from the first
    one the probe received; discovery on a loaded machine takes seconds, hence the
    generous ``timeout`` [s] of wall time, after which TimeoutError is raised. The probe
    is gone when this returns (it holds none of the run's shared memory: UDP only).
    """
    stamps = []
    with _udp_only():
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain_id)
    node = None
    try:
        node = rclpy.create_node('cfc_test_probe', context=context)
        node.create_subscription(
            Odometry, topic, lambda m: stamps.append(m.header.stamp.sec * 10**9
                                                     + m.header.stamp.nanosec),
            qos_profile_sensor_data)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + timeout
        while not stamps or (stamps[-1] - stamps[0]) * 1e-9 < seconds:
            if time.monotonic() > end:
                raise TimeoutError(f'{topic}: {len(stamps)} stamps in {timeout} s, '
                                   f'not {seconds} s of them')
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
    finally:
        with bounded_teardown():  # a Fast DDS hang ends this worker, never the suite
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    return (stamps[-1] - stamps[0]) * 1e-9
