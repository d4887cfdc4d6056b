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

All reliable, depth 100. Every own odometry message is one control step at its stamp, so
the command answers the newest state at once and the controller's time is the
simulation's. Neighbour positions are extrapolated to that stamp (`PoseTrack`).

Staleness is judged on the node's clock (so it works the same on ``/clock``): a
neighbour or leader pose older than ``stale_timeout`` (0.45 s, so that a dead neighbour
is detected within 0.5 s) makes the follower brake to rest,
said once in the log; control resumes when poses return. A QoS deadline would measure
wall time, which in a lockstep run faster than real time is not the simulation's time.

With ``lockstep`` (`cfc_vehicle_sim.lockstep`) the step at an own odometry stamp waits
until every watched pose of that instant is in, then acknowledges it: the poses are
never stale or extrapolated, and the result does not depend on delivery order.
"""

import math

from cfc_msgs.msg import EdgeForce, FormationForce, VehicleCommand
from cfc_vehicle_sim.conversions import planar_odometry, planar_pose, stamp_to_seconds
from cfc_vehicle_sim.lockstep import declare_lockstep
from cfc_vehicle_sim.node_main import run_node
from cfc_vehicle_sim.parameters import VehicleParameters
from cfc_vehicle_sim.qos import data_qos
from cfc_vehicle_sim.ros_parameters import (declare_dataclass, declare_required_file,
                                            declare_value)
from cfc_vehicle_sim.speed_control import SpeedLoopGains
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node

from .controller import ControllerGains, FollowerController
from .forces import follower_forces
from .formation import load_formation
from .pose_track import PoseTrack

NODE_NAME = 'follower'
WORLD_FRAME = 'map'
# A neighbour pose older than this [s] makes the follower brake. It is judged at each
# control step (10 ms), so the follower brakes before a pose is 0.5 s old: a dead
# neighbour is detected within 0.5 s.
STALE_TIMEOUT = 0.45


def _vector(array):
    return Vector3(x=float(array[0]), y=float(array[1]), z=0.0)


class FollowerNode(Node):
    """Computes the formation forces on one follower and turns them into commands."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.formation = load_formation(declare_required_file(
            self, 'formation_file', 'Path of the formation YAML file'))
        self.damping = declare_value(self, 'damping', True, 'Whether the dampers act.')
        self.stale_timeout = declare_value(
            self, 'stale_timeout', STALE_TIMEOUT,
            'A neighbour pose older than this [s] makes the follower brake to rest.',
            (0.01, 3600.0))
        self.vehicle = declare_dataclass(self, VehicleParameters)
        self.lockstep = declare_lockstep(self)
        self.pending = None  # lockstep: the odometry stamp waiting for its poses
        self.controller = FollowerController(
            declare_dataclass(self, ControllerGains, prefix='controller.'), self.vehicle,
            declare_dataclass(self, SpeedLoopGains, prefix='speed_loop.'))

        self.name = self.get_namespace().strip('/')
        if self.name not in self.formation.followers:
            raise ValueError(f'{self.name or "(no namespace)"} is not a follower of formation '
                             f'{self.formation.name} (followers: '
                             f'{", ".join(self.formation.followers)})')
        self.leader = self.formation.leader
        watched = dict.fromkeys(self.formation.neighbours_of(self.name) + [self.leader])
        self.tracks = {name: PoseTrack() for name in [self.name, *watched]}
        self.last_receipt = dict.fromkeys(watched)
        self.dropped_poses = 0
        self.stale = None  # names that were stale at the last step, None before the first
        self.last_control_time = None
        self.speed = 0.0

        inputs = data_qos(self.lockstep is not None, realtime=10)
        outputs = data_qos(self.lockstep is not None)
        for name in watched:
            self.create_subscription(
                PoseStamped, f'/{name}/pose',
                lambda message, name=name: self._on_neighbour_pose(name, message), inputs)
        self.create_subscription(Odometry, f'/{self.name}/odom', self._on_own_odom, inputs)
        self.command_pub = self.create_publisher(VehicleCommand, f'/{self.name}/command',
                                                 outputs)
        self.force_pub = self.create_publisher(
            FormationForce, f'/{self.name}/formation_force', outputs)
        self.get_logger().info(
            f'{self.name} in {self.formation.name}: neighbours '
            f'{", ".join(self.formation.neighbours_of(self.name))}, '
            f'damping {"on" if self.damping else "off"}')

    def _take_pose(self, name, stamp, x, y, yaw):
        if not self.tracks[name].update(stamp, x, y, yaw):
            self.dropped_poses += 1
            self.get_logger().warning(
                f'dropped a pose of {name} with a non-finite or implausible value '
                f'({self.dropped_poses} so far)', throttle_duration_sec=1.0)
            return False
        return True

    def _on_neighbour_pose(self, name, message):
        if self._take_pose(name, *planar_pose(message)):
            self.last_receipt[name] = self.get_clock().now()
            if self.pending is not None:
                self._lockstep_step()

    def _on_own_odom(self, message):
        *pose, speed = planar_odometry(message)
        if not math.isfinite(speed) or not self._take_pose(self.name, *pose):
            return
        self.speed = speed
        if self.lockstep is None:
            self._control(message.header.stamp)
        else:
            self.pending = message.header.stamp
            self._lockstep_step()

    def _lockstep_step(self):
        t = stamp_to_seconds(self.pending)
        if all(track.known and track.stamp >= t for track in self.tracks.values()):
            stamp, self.pending = self.pending, None
            self._control(stamp)
            self.lockstep.ack(stamp)

    def _stale_neighbours(self):
        now = self.get_clock().now()
        limit = self.stale_timeout * 1e9
        return [name for name, receipt in self.last_receipt.items()
                if receipt is None or (now - receipt).nanoseconds > limit]

    def _control(self, stamp):
        t = stamp_to_seconds(stamp)
        stale = self._stale_neighbours() if self.lockstep is None else []
        if stale != self.stale:
            self._log_staleness(stale)
            self.stale = stale
        dt = 0.0 if self.last_control_time is None else max(t - self.last_control_time, 0.0)
        self.last_control_time = t
        if stale:
            self._publish_command(stamp, -self.vehicle.max_throttle_force, 0.0)
            return

        own = self.tracks[self.name]
        positions = {name: track.position_at(t) for name, track in self.tracks.items()}
        velocities = {name: track.velocity for name, track in self.tracks.items()}
        # The own velocity is known exactly: the speed along the heading.
        velocities[self.name] = self.speed * np.array([math.cos(own.heading),
                                                       math.sin(own.heading)])
        leader_heading = self.tracks[self.leader].heading
        forces = follower_forces(self.formation, self.name, positions, velocities,
                                 leader_heading, damping=self.damping)
        output = self.controller.update(forces.resultant, own.heading, self.speed, dt)
        values = (output.throttle_force, output.steering_angle, output.desired_speed,
                  output.desired_heading, *forces.resultant)
        if not all(math.isfinite(value) for value in values):
            self.get_logger().error('non-finite control output: braking',
                                    throttle_duration_sec=1.0)
            self.controller.reset()
            self._publish_command(stamp, -self.vehicle.max_throttle_force, 0.0)
            return
        self._publish_command(stamp, output.throttle_force, output.steering_angle)

        message = FormationForce()
        message.header.stamp = stamp
        message.header.frame_id = WORLD_FRAME
        message.vehicle = self.name
        message.edges = [EdgeForce(neighbour=edge.neighbour,
                                   linear_spring=_vector(edge.linear_spring),
                                   torsional_spring=_vector(edge.torsional_spring),
                                   damper=_vector(edge.damper)) for edge in forces.edges]
        message.resultant = _vector(forces.resultant)
        message.desired_speed = float(output.desired_speed)
        message.desired_heading = float(output.desired_heading)
        message.dropped_poses = self.dropped_poses
        self.force_pub.publish(message)

    def _publish_command(self, stamp, throttle, steering):
        command = VehicleCommand(throttle_force=float(throttle), steering_angle=float(steering))
        command.header.stamp = stamp
        self.command_pub.publish(command)

    def _log_staleness(self, stale):
        logger = self.get_logger()
        if stale and self.stale is None:
            logger.info(f'waiting for poses of {", ".join(stale)}: holding at rest')
        elif stale:
            logger.warning(f'no pose from {", ".join(stale)} for over '
                           f'{self.stale_timeout:g} s: braking to rest')
        elif self.stale is None:
            logger.info('poses of every neighbour received: following')
        else:
            logger.info(f'poses from {", ".join(self.stale)} again: following')


def main(args=None):
    return run_node(FollowerNode, 'follower', args)
