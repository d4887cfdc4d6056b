"""In-process ROS test harness: a private context, an executor, a probe node and /clock."""

import time

from cfc_common.conversions import yaw_to_quaternion
from cfc_common.teardown import bounded_teardown
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock


class Harness:
    """Nodes under test plus a ``probe`` node that publishes /clock and test inputs."""

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain.domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.probe = rclpy.create_node('probe', context=self.context)
        self.executor.add_node(self.probe)
        self.clock_pub = self.probe.create_publisher(Clock, '/clock', 10)
        self.nodes = []
        self.now_ns = 0

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def collect(self, message_type, topic, depth=1000):
        """Subscribe the probe to ``topic``; return the list the messages go into."""
        received = []
        self.probe.create_subscription(message_type, topic, received.append, depth)
        return received

    def spin_until(self, predicate, timeout=5.0):
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise TimeoutError('condition not reached in time')
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def set_clock(self, nanoseconds):
        self.now_ns = nanoseconds
        self.clock_pub.publish(Clock(clock=self.stamp()))

    def stamp(self):
        return rclpy.time.Time(nanoseconds=self.now_ns).to_msg()

    def odometry(self, name, x, y, yaw=0.0, speed=0.0):
        """Return the nav_msgs/Odometry of vehicle ``name`` now, as a vehicle sends it."""
        message = Odometry()
        message.header.stamp = self.stamp()
        message.header.frame_id = 'map'
        message.child_frame_id = f'{name}/base_link'
        pose = message.pose.pose
        pose.position.x, pose.position.y = x, y
        o = pose.orientation
        o.x, o.y, o.z, o.w = yaw_to_quaternion(yaw)
        message.twist.twist.linear.x = speed
        return message

    def close(self):
        self.executor.shutdown()
        with bounded_teardown():  # a Fast DDS hang ends this worker, never the suite
            for node in self.nodes:
                node.destroy_node()
            self.probe.destroy_node()
            rclpy.try_shutdown(context=self.context)
