"""
One follower: its neighbours' poses in, throttle and steering commands out.

The follower's name is the node's namespace (``/f1/follower`` drives ``f1``):

========  ===============================  ====================================
 dir       topic                            type
========  ===============================  ====================================
 in        ``/<self>/odom``                 nav_msgs/Odometry (own pose and speed)
 in        ``/<neighbour>/pose``            geometry_msgs/PoseStamped, per neighbour
 in        ``/<leader>/pose``               geometry_msgs/PoseStamped (its heading)
 out       ``/<self>/command``              cfc_msgs/VehicleCommand
 out       ``/<self>/formation_force``      cfc_msgs/FormationForce
========  ===============================  ====================================

All reliable, depth 100. An adapter around `cfc_core.follower_core.FollowerCore`: the
pose callbacks store, every own odometry message is one control step at its stamp, so
the command answers the newest state at once and the controller's time is the
simulation's. Staleness is judged on the node's clock (so it works the same on
``/clock``): a neighbour or leader pose older than ``stale_timeout`` makes the follower
brake to rest, said once in the log; control resumes when poses return. A QoS deadline
would measure wall time, which in a lockstep run faster than real time is not the
simulation's time.

With ``lockstep`` (`cfc_bringup.lockstep_clock`) the step at an own odometry stamp waits
until every watched pose of that instant is in, then acknowledges it: the poses are
never stale or extrapolated, and the result does not depend on delivery order.
"""

from cfc_common.conversions import odometry_of, pose_of
from cfc_common.lockstep import declare_lockstep
from cfc_common.messages import command_message, formation_force_message, time_message
from cfc_common.node_main import run_node
from cfc_common.qos import data_qos
from cfc_common.ros_parameters import (declare_dataclass, declare_required_file,
                                       declare_value)
from cfc_common.topics import command_topic, formation_force_topic, odom_topic, pose_topic
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore, STALE_TIMEOUT, staleness_message
from cfc_core.formation import load_formation
from cfc_core.parameters import VehicleParameters
from cfc_core.speed_control import SpeedLoopGains
from cfc_msgs.msg import FormationForce, VehicleCommand
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node

NODE_NAME = 'follower'


class FollowerNode(Node):
    """Computes the formation forces on one follower and turns them into commands."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        formation = load_formation(declare_required_file(
            self, 'formation_file', 'Path of the formation YAML file'))
        damping = declare_value(self, 'damping', True, 'Whether the dampers act.')
        stale_timeout = declare_value(
            self, 'stale_timeout', STALE_TIMEOUT,
            'A neighbour pose older than this [s] makes the follower brake to rest.',
            (0.01, 3600.0))
        vehicle = declare_dataclass(self, VehicleParameters)
        self.lockstep = declare_lockstep(self)
        self.pending = None  # lockstep: [ns] of the own state waiting for its poses
        self.name = self.get_namespace().strip('/')
        self.core = FollowerCore(
            formation, self.name, vehicle,
            declare_dataclass(self, ControllerGains, prefix='controller.'),
            declare_dataclass(self, SpeedLoopGains, prefix='speed_loop.'),
            damping=damping, stale_timeout=stale_timeout)

        inputs = data_qos(self.lockstep is not None, realtime=10)
        outputs = data_qos(self.lockstep is not None)
        for name in self.core.watched:
            self.create_subscription(
                PoseStamped, pose_topic(name),
                lambda message, name=name: self._on_neighbour_pose(name, message), inputs)
        self.create_subscription(Odometry, odom_topic(self.name), self._on_own_odom, inputs)
        self.command_pub = self.create_publisher(VehicleCommand, command_topic(self.name),
                                                 outputs)
        self.force_pub = self.create_publisher(
            FormationForce, formation_force_topic(self.name), outputs)
        self.get_logger().info(
            f'{self.name} in {formation.name}: neighbours '
            f'{", ".join(formation.neighbours_of(self.name))}, '
            f'damping {"on" if damping else "off"}')

    def _dropped(self, name):
        self.get_logger().warning(
            f'dropped a pose of {name} with a non-finite or implausible value '
            f'({self.core.dropped_poses} so far)', throttle_duration_sec=1.0)

    def _on_neighbour_pose(self, name, message):
        # Staleness is judged in real time only: in lockstep the step waits for its poses.
        receipt = None if self.lockstep is not None else self.get_clock().now().nanoseconds
        if not self.core.take_pose(name, *pose_of(message), receipt_ns=receipt):
            self._dropped(name)
        elif self.pending is not None:
            self._lockstep_step()

    def _on_own_odom(self, message):
        t_ns, x, y, yaw, speed = odometry_of(message)
        if not self.core.take_own_state(t_ns, x, y, yaw, speed):
            self._dropped(self.name)
            return
        if self.lockstep is None:
            self._control(t_ns, self.get_clock().now().nanoseconds)
        else:
            self.pending = t_ns
            self._lockstep_step()

    def _lockstep_step(self):
        if self.core.ready(self.pending):
            t_ns, self.pending = self.pending, None
            self._control(t_ns, None)
            self.lockstep.ack(time_message(t_ns))

    def _control(self, t_ns, now_ns):
        step = self.core.update(t_ns, now_ns)
        change = staleness_message(step.stale_before, step.stale, self.core.stale_timeout)
        if change is not None:
            level, text = change
            if level == 'warning':
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        if step.non_finite:
            self.get_logger().error('non-finite control output: braking',
                                    throttle_duration_sec=1.0)
        self.command_pub.publish(command_message(t_ns, step.throttle_force,
                                                 step.steering_angle))
        if step.forces is not None:
            self.force_pub.publish(formation_force_message(self.name, step))


def main(args=None):
    return run_node(FollowerNode, 'follower', args)
