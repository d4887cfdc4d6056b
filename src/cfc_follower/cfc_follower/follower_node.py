"""
One follower: its neighbours' states in, throttle and steering commands out.

The follower's name is the node's namespace (``/f1/follower`` drives ``f1``):

========  ===============================  ============================  ==================
 dir       topic                            type                          when
========  ===============================  ============================  ==================
 in        ``/<self>/odom``                 nav_msgs/Odometry             own pose and speed
 in        ``/<neighbour>/odom``            nav_msgs/Odometry             per neighbour
 in        ``/<leader>/odom``               nav_msgs/Odometry             (its heading)
 in        ``/<other>/odom``                nav_msgs/Odometry             every other vehicle
 in        ``/tf_static``                   tf2_msgs/TFMessage            latched: map -> odom
 in        ``/obstacles``                   cfc_msgs/ObstacleArray        latched
 in        ``/formation/transition``        cfc_msgs/FormationChange      latched, each change
 out       ``/<self>/command``              cfc_msgs/VehicleCommand       every own state
 out       ``/<self>/formation_force``      cfc_msgs/FormationForce       diagnostics_rate
========  ===============================  ============================  ==================

All reliable, depth 100. An adapter around `cfc_core.follower_core.FollowerCore`: the
state callbacks store (the odometry taken as its CDR bytes and read by
`cfc_common.odometry_wire`, each in its vehicle's ``<v>/odom`` and composed with map ->
``<v>/odom`` from ``/tf_static``: `cfc_common.map_odometry`; the dampers take each
neighbour's measured speed), every own
odometry message is one control step at its stamp, so the command answers the newest
state at once and the controller's time is the simulation's. Staleness is judged on the
node's clock: a neighbour or leader state older than ``stale_timeout`` makes the
follower brake to rest, said once in the log; control resumes when states return. A QoS
deadline would measure wall time, which in a lockstep run faster than real time is not
the simulation's time. The formation forces are a diagnostic (`cfc_core.diagnostics`).

With the formation's vehicle repulsion on (its default), the follower also takes the
odometry of every other vehicle of the formation: their bodies repel it
(`cfc_core.vehicle_repulsion`). Only a neighbour's or the leader's silence makes it
brake; another vehicle repels from its latest state.

Obstacles (the latest ``/obstacles``) repel the follower (`cfc_core.obstacles`); with
``wait_for_obstacles`` it holds at rest until the first ``/obstacles`` is in (``cfc-run``
sets it: the monitor publishes them at its start, so that the first step sees them). A
formation change from ``/formation/transition`` (accepted by the monitor's
``/formation/change``) goes to the core's schedule; new neighbours are subscribed to at
once.

Anyone on the domain can publish on these topics. A message with a non-finite or
out-of-range field (an obstacle's radius not finite or not > 0, a non-finite position, a
change that is not a formation or whose transition is not finite and > 0, a non-finite
or implausible state) is dropped whole and counted per topic
(`cfc_common.conversions`: the rules of the start-up checks); the follower keeps the
last good value, and its /diagnostics is WARN naming the topic.

With ``lockstep`` (`cfc_bringup.lockstep_clock`) the step at an own odometry stamp waits
until every watched state of that instant is in: the states are never stale or
extrapolated, and the result does not depend on delivery order. It sends no
acknowledgement: the vehicle waits for its command before its next step.
"""

from cfc_common.conversions import change_of, DroppedInputs, obstacles_of, stamp_to_ns
from cfc_common.lockstep import declare_lockstep
from cfc_common.map_odometry import MapOdometry
from cfc_common.messages import command_message, formation_force_message, PLAIN, serialized
from cfc_common.node_main import run_node
from cfc_common.qos import CHANGES_QOS, data_qos, OBSTACLES_QOS
from cfc_common.ros_parameters import (declare_dataclass, declare_diagnostics_rate,
                                       declare_formation_constants, declare_live_dataclass,
                                       declare_required_file,
                                       declare_value)
from cfc_common.status import CHANGES_KEY, ERROR, OBSTACLE_SETS_KEY, OK, StatusReporter, WARN
from cfc_common.topics import (command_topic, formation_force_topic, OBSTACLES_TOPIC,
                               odom_topic, TRANSITION_TOPIC)
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore, STALE_TIMEOUT, staleness_message
from cfc_core.formation import load_formation
from cfc_core.parameters import VehicleParameters
from cfc_core.speed_control import SpeedLoopGains
from cfc_msgs.msg import FormationChange, FormationForce, ObstacleArray, VehicleCommand
from nav_msgs.msg import Odometry
from rclpy.node import Node

NODE_NAME = 'follower'


class FollowerNode(Node):
    """Computes the formation forces on one follower and turns them into commands."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        # The formation's constants may be set while the run goes (from the next step).
        formation = declare_formation_constants(
            self, load_formation(declare_required_file(
                self, 'formation_file', 'Path of the formation YAML file')),
            lambda new: self.core.set_formation(new))
        damping = declare_value(self, 'damping', True, 'Whether the dampers act.')
        stale_timeout = declare_value(
            self, 'stale_timeout', STALE_TIMEOUT,
            'A neighbour state older than this [s] makes the follower brake to rest.',
            (0.01, 3600.0))
        vehicle = declare_dataclass(self, VehicleParameters)
        self.lockstep = declare_lockstep(self)
        self.pending = None  # lockstep: [ns] of the own state waiting for its inputs
        self.name = self.get_namespace().strip('/')
        # The gains may be set while the run goes; they apply from the next step.
        self.core = FollowerCore(
            formation, self.name, vehicle,
            declare_live_dataclass(self, ControllerGains, 'controller.',
                                   lambda gains: self.core.set_controller_gains(gains)),
            declare_live_dataclass(self, SpeedLoopGains, 'speed_loop.',
                                   lambda gains: self.core.set_speed_gains(gains)),
            damping=damping, stale_timeout=stale_timeout,
            diagnostics_rate=declare_diagnostics_rate(self),
            wait_for_obstacles=declare_value(
                self, 'wait_for_obstacles', False,
                'Hold at rest until the first /obstacles is in.'))

        self.inputs = data_qos(self.lockstep, realtime=10)
        outputs = data_qos(self.lockstep)
        self.dropped = DroppedInputs()  # bad messages, per topic
        self.odometry = MapOdometry(self, self.dropped)
        for name in (*self.core.watched, *self.core.nearby):
            self._subscribe_neighbour(name)
        self.create_subscription(ObstacleArray, OBSTACLES_TOPIC, self._on_obstacles,
                                 OBSTACLES_QOS)
        self.create_subscription(FormationChange, TRANSITION_TOPIC, self._on_change,
                                 CHANGES_QOS)
        self.changes = 0  # the sequence number of the last change taken
        self.refused_change = None  # why the last change was refused, for /diagnostics
        own = odom_topic(self.name)
        self.create_subscription(Odometry, own, self.odometry.reader(own, self._on_own_odom),
                                 self.inputs, raw=True)
        self.command_pub = self.create_publisher(VehicleCommand, command_topic(self.name),
                                                 outputs)
        self.force_pub = self.create_publisher(
            FormationForce, formation_force_topic(self.name), outputs)
        self.last_step = None
        self.status = StatusReporter(self, self.name, self._assess)
        self.get_logger().info(
            f'{self.name} in {formation.name}: neighbours '
            f'{", ".join(formation.neighbours_of(self.name))}, '
            f'damping {"on" if damping else "off"}')

    def _subscribe_neighbour(self, name):
        topic = odom_topic(name)
        self.create_subscription(
            Odometry, topic, self.odometry.reader(
                topic, lambda state, name=name: self._on_neighbour_state(name, state)),
            self.inputs, raw=True)

    def _dropped_message(self, topic):
        self.get_logger().warning(self.dropped.line(topic), throttle_duration_sec=1.0)

    def _on_obstacles(self, message):
        obstacles = self.dropped.take(OBSTACLES_TOPIC, obstacles_of, message)
        if obstacles is None:
            self._dropped_message(OBSTACLES_TOPIC)
            return
        self.core.set_obstacles(obstacles, stamp_to_ns(message.header.stamp))
        self.get_logger().info(f'{len(obstacles)} obstacles on {OBSTACLES_TOPIC}')
        if self.pending is not None:
            self._lockstep_step()

    def _on_change(self, message):
        if message.sequence <= self.changes:
            return  # taken already
        change = self.dropped.take(TRANSITION_TOPIC, change_of, message,
                                   f'{TRANSITION_TOPIC} {message.formation}')
        if change is None:  # not counted as taken: a good change of that number may follow
            self._dropped_message(TRANSITION_TOPIC)
            return
        self.changes = message.sequence
        target, start, duration = change
        try:
            new = self.core.add_change(target, start, duration)
        except ValueError as error:
            self.refused_change = f'refused the change to {message.formation}: {error}'
            self.get_logger().error(self.refused_change)
            return
        for name in new:
            self._subscribe_neighbour(name)
        last = self.core.last_control_time
        late = '' if last is None or last <= start else \
            f' (WARNING: it arrived {last - start:.3f} s after its start)'
        self.get_logger().info(f'changing to {target.name} from {start:g} s over '
                               f'{duration:g} s{late}'
                               + (f'; new neighbours {", ".join(new)}' if new else ''))

    def _assess(self):
        """Return the follower's level, message and key values for /diagnostics."""
        step, core = self.last_step, self.core
        values = {'dropped states': core.dropped_poses, **self.dropped.values(),
                  CHANGES_KEY: len(core.schedule.changes),
                  OBSTACLE_SETS_KEY: core.obstacle_schedule.count,
                  'stale neighbours': ', '.join(step.stale) if step else '',
                  'desired speed [m/s]': f'{step.desired_speed:.3f}' if step else '-'}
        if step is None:
            return OK, 'waiting for its first state', values
        if self.refused_change:
            return ERROR, self.refused_change, values
        if step.stale:
            return (ERROR, f'braking for safety: no state of {", ".join(step.stale)} within '
                           f'{core.stale_timeout:g} s', values)
        if step.non_finite:
            return ERROR, 'braking for safety: non-finite control output', values
        if self.dropped.counts:
            return WARN, self.dropped.warning(), values
        return OK, 'holding its place in the formation', values

    def _dropped(self, name):
        self.dropped.drop(odom_topic(name), 'a non-finite or implausible state')
        self.get_logger().warning(
            f'dropped a state of {name} with a non-finite or implausible value '
            f'({self.core.dropped_poses} so far)', throttle_duration_sec=1.0)

    def _on_neighbour_state(self, name, state):
        self.status.heard()
        # Staleness is judged in real time only: in lockstep the step waits for its inputs.
        receipt = None if self.lockstep else self.get_clock().now().nanoseconds
        if not self.core.take_state(name, *state, receipt_ns=receipt):
            self._dropped(name)
        elif self.pending is not None:
            self._lockstep_step()

    def _on_own_odom(self, state):
        if not self.core.take_state(self.name, *state):
            self._dropped(self.name)
            return
        if self.lockstep:
            self.pending = state[0]
            self._lockstep_step()
        else:
            self._control(state[0], self.get_clock().now().nanoseconds)

    def _lockstep_step(self):
        if self.core.ready(self.pending):
            t_ns, self.pending = self.pending, None
            self._control(t_ns, None)

    def _control(self, t_ns, now_ns):
        step = self.last_step = self.core.update(t_ns, now_ns)
        self.status.step()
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
        self.command_pub.publish(serialized(command_message(
            t_ns, step.throttle_force, step.steering_angle, PLAIN)))
        if step.diagnostics:
            self.force_pub.publish(serialized(formation_force_message(self.name, step, PLAIN)))


def main(args=None):
    return run_node(FollowerNode, 'follower', args)
