"""
The leader: follows the path generated from a waypoint file, once told to start.

The leader's name is the node's namespace (``/leader/leader`` drives ``leader``):

========  =========================  ==============================================
 dir       topic / service            type, QoS
========  =========================  ==============================================
 in        ``/<l>/odom``              nav_msgs/Odometry, from its vehicle (pose, speed)
 in        ``/obstacles``             cfc_msgs/ObstacleArray, latched: it stops short
 in        ``/<f>/odom``              nav_msgs/Odometry of every follower, with ``pacing``
 in        ``/tf_static``             tf2_msgs/TFMessage, latched: map -> each ``<v>/odom``
 out       ``/<l>/command``           cfc_msgs/VehicleCommand, reliable, depth 100
 out       ``/<l>/path``              nav_msgs/Path, reliable, transient local (latched)
 out       ``/<l>/progress``          cfc_msgs/LeaderProgress, reliable, depth 100,
                                      at ``diagnostics_rate`` and when done
 service   ``/<l>/start``             std_srvs/Trigger: begin driving
========  =========================  ==============================================

An adapter around `cfc_core.leader_core.LeaderCore`. Until ``start`` is called (or with
``autostart``) the leader holds its vehicle at rest, so an orchestrator can start it
once every node has matched its inputs. Every odometry message (taken as its CDR bytes,
`cfc_common.odometry_wire`, in map through ``/tf_static``: `cfc_common.map_odometry`) is
one control step at its stamp. The progress is a
diagnostic (`cfc_core.diagnostics`), sent also at the step the leader is done. With
``lockstep`` (`cfc_bringup.lockstep_clock`) it sends no acknowledgement (its vehicle
waits for the command), and the path is stamped at the run's start, 0.

It stops short of an obstacle of the latest ``/obstacles`` on its path, waits while the
path is blocked and goes on once it is clear (`cfc_core.yielding`, parameters
``obstacle_yield.*``); with ``wait_for_obstacles`` (``cfc-run`` sets it) it holds at rest
until the first ``/obstacles`` is in, and in lockstep answers no state before it. A bad
``/obstacles`` message (`cfc_common.conversions.obstacles_of`) is dropped, counted on
/diagnostics, and the obstacles held are kept.

With ``pacing`` (and ``formation_file``) it slows while a follower lags behind its place
(`cfc_core.pacing`, parameters ``pacing.*``): it takes every follower's odometry, and in
lockstep answers a state once every follower's of that instant is in.
"""

from cfc_common.conversions import DroppedInputs, obstacles_of, stamp_to_ns
from cfc_common.lockstep import declare_lockstep
from cfc_common.map_odometry import MapOdometry
from cfc_common.messages import (command_message, path_message, PLAIN, progress_message,
                                 serialized)
from cfc_common.node_main import run_node
from cfc_common.qos import data_qos, LATCHED_QOS, OBSTACLES_QOS
from cfc_common.ros_parameters import (declare_dataclass, declare_diagnostics_rate,
                                       declare_live_dataclass, declare_required_file,
                                       declare_value)
from cfc_common.status import OBSTACLE_SETS_KEY, OK, StatusReporter, WARN
from cfc_common.topics import command_topic, OBSTACLES_TOPIC, odom_topic, path_topic, \
    progress_topic, start_service
from cfc_core.formation import load_formation
from cfc_core.leader_core import LeaderCore
from cfc_core.pacing import PacingParameters
from cfc_core.parameters import VehicleParameters
from cfc_core.path import load_path
from cfc_core.speed_control import SpeedLoopGains
from cfc_core.tracking import PurePursuitGains, SpeedLimits
from cfc_core.yielding import YieldParameters
from cfc_msgs.msg import LeaderProgress, ObstacleArray, VehicleCommand
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from std_srvs.srv import Trigger

NODE_NAME = 'leader'


class LeaderNode(Node):
    """Drives the leader's vehicle along its path and reports its progress."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        waypoint_file = declare_required_file(
            self, 'waypoint_file', 'Path of the waypoint YAML file')
        autostart = declare_value(
            self, 'autostart', False, 'Start driving at once instead of waiting for start.')
        vehicle = declare_dataclass(self, VehicleParameters)
        self.lockstep = declare_lockstep(self)
        self.path = load_path(waypoint_file, vehicle.min_turning_radius)
        # The speed profile may be set while the run goes: rebuilt, from the next step.
        limits = declare_live_dataclass(self, SpeedLimits, 'speed_profile.',
                                        lambda new: self.core.set_speed_limits(new))
        paced = declare_value(self, 'pacing', False,
                              'Slow while a follower lags behind its place (cfc_core.pacing).')
        formation = load_formation(declare_required_file(
            self, 'formation_file', 'Path of the formation YAML file (for pacing)')) \
            if paced else None
        self.core = LeaderCore(
            self.path, vehicle,
            pursuit_gains=declare_dataclass(self, PurePursuitGains, prefix='pure_pursuit.'),
            speed_limits=limits,
            speed_gains=declare_dataclass(self, SpeedLoopGains, prefix='speed_loop.'),
            started=autostart, diagnostics_rate=declare_diagnostics_rate(self),
            yield_parameters=declare_dataclass(self, YieldParameters, prefix='obstacle_yield.'),
            wait_for_obstacles=declare_value(
                self, 'wait_for_obstacles', False,
                'Hold at rest until the first /obstacles is in.'),
            formation=formation,
            pacing=declare_dataclass(self, PacingParameters, prefix='pacing.') if paced
            else None)
        self.pending = None  # lockstep: the state that waits for the obstacles or followers
        self.inputs_dropped = DroppedInputs()  # bad /obstacles, /tf_static
        self.name = self.get_namespace().strip('/') or NODE_NAME

        outputs = data_qos(self.lockstep)
        self.command_pub = self.create_publisher(VehicleCommand, command_topic(self.name),
                                                 outputs)
        self.progress_pub = self.create_publisher(LeaderProgress, progress_topic(self.name),
                                                  outputs)
        self.path_pub = self.create_publisher(Path, path_topic(self.name), LATCHED_QOS)
        self.odometry = MapOdometry(self, self.inputs_dropped)
        self.create_subscription(Odometry, odom_topic(self.name),
                                 self.odometry.reader(odom_topic(self.name), self._on_odom),
                                 data_qos(self.lockstep, realtime=10), raw=True)
        self.create_subscription(ObstacleArray, OBSTACLES_TOPIC, self._on_obstacles,
                                 OBSTACLES_QOS)
        for follower in formation.followers if paced else ():
            self.create_subscription(
                Odometry, odom_topic(follower),
                self.odometry.reader(odom_topic(follower), lambda state, name=follower:
                                     self._on_follower_state(name, state)),
                data_qos(self.lockstep, realtime=10), raw=True)
        self.create_service(Trigger, start_service(self.name), self._on_start)
        self.path_pub.publish(path_message(
            self.path, 0 if self.lockstep else self.get_clock().now().nanoseconds))
        self.last_step = None
        self.dropped = 0
        self.status = StatusReporter(self, self.name, self._assess)
        self.get_logger().info(
            f'path {self.path.name or waypoint_file}: {self.path.length:.1f} m, cruise '
            f'{limits.cruise_speed:g} m/s; '
            f'{"driving" if self.core.started else "waiting for start"}')

    def _assess(self):
        """Return the leader's level, message and key values for /diagnostics."""
        step = self.last_step
        values = {'progress': f'{step.fraction:.4f}' if step else '-',
                  'cross-track error [m]': f'{step.cross_track_error:.3f}' if step else '-',
                  'dropped states': self.dropped, **self.inputs_dropped.values(),
                  OBSTACLE_SETS_KEY: self.core.obstacle_schedule.count}
        if self.dropped:
            return WARN, (f'dropped {self.dropped} non-finite odometry messages on '
                          f'{odom_topic(self.name)}'), values
        if self.inputs_dropped.counts:
            return WARN, self.inputs_dropped.warning(), values
        if not self.core.started:
            return OK, 'waiting for start', values
        if not self.core.obstacles_known:
            return OK, f'waiting for {OBSTACLES_TOPIC}', values
        if step and step.paced and not step.done:
            return OK, (f'pacing: slowed for {step.lagging}, {step.lag:.2f} m behind its '
                        f'place'), values
        if step and step.blocked_by >= 0 and not step.done:
            return OK, (f'yielding to obstacle {step.blocked_by} on the path: stop '
                        f'{max(step.stop_distance, 0.0):.2f} m ahead'), values
        return OK, 'done' if step and step.done else 'driving the path', values

    def _on_start(self, request, response):
        if self.core.start():
            response.success, response.message = True, 'driving'
            self.get_logger().info('start: driving the path')
        else:
            response.success, response.message = True, 'already driving'
        return response

    def _on_obstacles(self, message):
        obstacles = self.inputs_dropped.take(OBSTACLES_TOPIC, obstacles_of, message)
        if obstacles is None:
            self.get_logger().warning(self.inputs_dropped.line(OBSTACLES_TOPIC),
                                      throttle_duration_sec=1.0)
            return
        self.core.set_obstacles(obstacles, stamp_to_ns(message.header.stamp))
        self.get_logger().info(f'{len(obstacles)} obstacles on {OBSTACLES_TOPIC}')
        self._step_pending()

    def _on_follower_state(self, name, state):
        receipt = None if self.lockstep else self.get_clock().now().nanoseconds
        self.core.take_state(name, *state, receipt_ns=receipt)  # a bad one: stale in time
        self._step_pending()

    def _step_pending(self):
        # Lockstep: the state that waited is answered once its inputs are in.
        if self.pending is not None and self.core.obstacles_known \
                and self.core.ready(self.pending[0]):
            pending, self.pending = self.pending, None
            self._step(pending)

    def _on_odom(self, state):
        self.status.heard()
        if self.lockstep and not (self.core.obstacles_known and self.core.ready(state[0])):
            self.pending = state  # its command waits for the obstacles, the followers
            return
        self._step(state)

    def _step(self, state):
        # Real time with pacing: its followers' states are judged stale against "now".
        now = None if self.lockstep or self.core.pacing is None \
            else self.get_clock().now().nanoseconds
        step = self.core.update(*state, now_ns=now)
        if step is None:
            self.dropped += 1
            self.get_logger().warning(
                f'dropped a non-finite odometry message on {odom_topic(self.name)} '
                f'({self.dropped} so far)', throttle_duration_sec=1.0)
            return
        if step.blocked_by != (self.last_step.blocked_by if self.last_step else -1):
            self.get_logger().info(
                f'yielding to obstacle {step.blocked_by} on the path: stopping '
                f'{max(step.stop_distance, 0.0):.2f} m ahead' if step.blocked_by >= 0
                else 'the path is clear: driving on')
        if step.paced != (self.last_step.paced if self.last_step else False):
            self.get_logger().info(
                f'pacing: slowing for {step.lagging}, {step.lag:.2f} m behind its place'
                if step.paced else 'pacing: the formation keeps up: back to the profile')
        self.last_step = step
        self.status.step()
        if step.just_done:
            self.get_logger().info(f'done: stopped {step.path_length - step.arc_length:.3f} m '
                                   f'before the last waypoint')
        self.command_pub.publish(serialized(command_message(
            step.t_ns, step.throttle_force, step.steering_angle, PLAIN)))
        if step.diagnostics:
            self.progress_pub.publish(serialized(progress_message(step, self.path.frame_id,
                                                                  PLAIN)))


def main(args=None):
    return run_node(LeaderNode, 'leader', args)
