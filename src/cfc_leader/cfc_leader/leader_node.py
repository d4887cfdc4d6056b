"""
The leader: follows the path generated from a waypoint file, once told to start.

The leader's name is the node's namespace (``/leader/leader`` drives ``leader``):

========  =========================  ==============================================
 dir       topic / service            type, QoS
========  =========================  ==============================================
 in        ``odom``                   nav_msgs/Odometry, from its vehicle (pose, speed)
 out       ``command``                cfc_msgs/VehicleCommand, reliable, depth 100
 out       ``path``                   nav_msgs/Path, reliable, transient local (latched)
 out       ``progress``               cfc_msgs/LeaderProgress, reliable, depth 100
 service   ``start``                  std_srvs/Trigger: begin driving
========  =========================  ==============================================

Until ``start`` is called (or with ``autostart``) the leader holds its vehicle at rest,
so an orchestrator can start it once every node has matched its inputs. Every odometry
message is one control step at its stamp (`cfc_leader.tracking.LeaderController`).
The vehicle's own pose (``pose``) comes from its dynamics node. With ``lockstep``
(`cfc_vehicle_sim.lockstep`) each step is acknowledged once its command is out.
"""

import math

from cfc_msgs.msg import LeaderProgress, VehicleCommand
from cfc_vehicle_sim.conversions import planar_odometry, yaw_to_quaternion
from cfc_vehicle_sim.lockstep import declare_lockstep
from cfc_vehicle_sim.node_main import run_node
from cfc_vehicle_sim.parameters import VehicleParameters
from cfc_vehicle_sim.qos import data_qos
from cfc_vehicle_sim.ros_parameters import (declare_dataclass, declare_required_file,
                                            declare_value)
from cfc_vehicle_sim.speed_control import SpeedLoopGains
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from .path import load_path
from .tracking import LeaderController, PurePursuitGains, SpeedLimits

NODE_NAME = 'leader'
PATH_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Spacing of the poses of the published path [m].
PATH_SPACING = 0.25


class LeaderNode(Node):
    """Drives the leader's vehicle along its path and reports its progress."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        waypoint_file = declare_required_file(
            self, 'waypoint_file', 'Path of the waypoint YAML file')
        self.autostart = declare_value(
            self, 'autostart', False, 'Start driving at once instead of waiting for start.')
        self.vehicle = declare_dataclass(self, VehicleParameters)
        self.lockstep = declare_lockstep(self)
        self.path = load_path(waypoint_file, self.vehicle.min_turning_radius)
        limits = declare_dataclass(self, SpeedLimits, prefix='speed_profile.')
        self.controller = LeaderController(
            self.path, self.vehicle,
            pursuit_gains=declare_dataclass(self, PurePursuitGains, prefix='pure_pursuit.'),
            speed_limits=limits,
            speed_gains=declare_dataclass(self, SpeedLoopGains, prefix='speed_loop.'))
        self.started = self.autostart
        self.done = False
        self.last_stamp = None
        self.name = self.get_namespace().strip('/') or NODE_NAME

        outputs = data_qos(self.lockstep is not None)
        self.command_pub = self.create_publisher(VehicleCommand, 'command', outputs)
        self.progress_pub = self.create_publisher(LeaderProgress, 'progress', outputs)
        self.path_pub = self.create_publisher(Path, 'path', PATH_QOS)
        self.create_subscription(Odometry, 'odom', self._on_odom,
                                 data_qos(self.lockstep is not None, realtime=10))
        self.create_service(Trigger, 'start', self._on_start)
        self.path_pub.publish(self._path_message())
        self.get_logger().info(
            f'path {self.path.name or waypoint_file}: {self.path.length:.1f} m, cruise '
            f'{limits.cruise_speed:g} m/s; {"driving" if self.started else "waiting for start"}')

    def _path_message(self):
        message = Path()
        message.header.frame_id = self.path.frame_id
        message.header.stamp = self.get_clock().now().to_msg()
        _, xs, ys, headings, _ = self.path.sample_uniform(PATH_SPACING)
        for x, y, heading in zip(xs, ys, headings):
            pose = PoseStamped()
            pose.header.frame_id = self.path.frame_id
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            o = pose.pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(float(heading))
            message.poses.append(pose)
        return message

    def _on_start(self, request, response):
        if self.started:
            response.success, response.message = True, 'already driving'
        else:
            self.started = True
            response.success, response.message = True, 'driving'
            self.get_logger().info('start: driving the path')
        return response

    def _on_odom(self, message):
        t, x, y, yaw, speed = planar_odometry(message)
        if not all(math.isfinite(v) for v in (x, y, yaw, speed)):
            self.get_logger().warning('dropped a non-finite odometry message',
                                      throttle_duration_sec=1.0)
            return
        dt = None if self.last_stamp is None else t - self.last_stamp
        self.last_stamp = t
        command = VehicleCommand()
        command.header.stamp = message.header.stamp
        if self.started and dt is not None and dt > 0.0:
            output = self.controller.update(x, y, yaw, speed, dt)
            command.throttle_force = float(output.throttle_force)
            command.steering_angle = float(output.steering_angle)
            arc_length, cross_track = output.arc_length, output.cross_track_error
            if output.finished and speed <= 0.0 and not self.done:
                self.done = True
                self.get_logger().info(f'done: stopped {self.path.length - arc_length:.3f} m '
                                       f'before the last waypoint')
        else:
            # Before the start: hold at rest.
            command.throttle_force = -self.vehicle.max_throttle_force if speed > 0.0 else 0.0
            arc_length, _, cross_track = self.path.closest((x, y))
        self.command_pub.publish(command)

        progress = LeaderProgress()
        progress.header.stamp = message.header.stamp
        progress.header.frame_id = self.path.frame_id
        progress.arc_length = float(arc_length)
        progress.path_length = float(self.path.length)
        progress.fraction = float(min(max(arc_length / self.path.length, 0.0), 1.0))
        progress.cross_track_error = float(cross_track)
        progress.done = self.done
        self.progress_pub.publish(progress)
        if self.lockstep is not None:
            self.lockstep.ack(message.header.stamp)


def main(args=None):
    return run_node(LeaderNode, 'leader', args)
