"""
The dynamics node of one vehicle: commands in, odometry and vehicle state out.

The vehicle's name is the node's namespace (``/f1/vehicle_sim`` simulates ``f1``):

========  ==========================  =============================  ===================
 dir       topic                       type                           when
========  ==========================  =============================  ===================
 in        ``/<v>/command``            cfc_msgs/VehicleCommand
 out       ``/<v>/odom``               nav_msgs/Odometry              every step
 out       ``/<v>/vehicle_state``      cfc_msgs/VehicleState          ``diagnostics_rate``
 out       ``/tf``                     tf2_msgs/TFMessage             ``tf_rate`` (50 Hz)
 out       ``/tf_static``              tf2_msgs/TFMessage             latched, at start
========  ==========================  =============================  ===================

All reliable, depth 100 (``/tf_static``: transient local, depth 1, as tf2_ros's static
broadcaster). The frames are REP-105's: the odometry is the vehicle's one state message,
pose in its odom frame ``<v>/odom``, forward speed and yaw rate in ``<v>/base_link``; it
is all the followers, the leader, the monitor and the recorder need, published as its CDR
bytes (`cfc_common.odometry_wire`). The odom frame's origin is the vehicle's start pose:
map -> ``<v>/odom`` goes out once on ``/tf_static`` (`cfc_core.frames.start_frame`), and
every reader composes the two (`cfc_common.map_odometry`). With ``publish_map_odom``
false it does not: a localiser owns map -> ``<v>/odom`` then (on ``/tf_static``). The
vehicle state (forces, steering) is a diagnostic (`cfc_core.diagnostics`). On ``/tf``
the odometry's pose is the transform ``<v>/odom`` -> ``<v>/base_link``, for RViz,
Foxglove and tf2 listeners.

With ``controller`` set (the orchestrator sets it: ``/<v>/follower``, or the leader's
``/<v>/leader``), the vehicle obeys only that node. DDS here is unauthenticated and
rclpy gives no publisher id with a message, so the vehicle watches who publishes on its
command topic (the graph's publisher info, looked up again whenever their number
changes): while any other node (or a second one of that name) publishes there, every
command is ignored and counted and an ERROR is logged naming the intruder; the command
timeout then brakes the vehicle to rest. A publisher whose node the graph does not
name yet (discovery learns an endpoint before its node's name; on a busy machine
seconds before) is neither obeyed nor refused: its latest command is held and judged
again every 50 ms of wall time. (Refusing it made a lockstep run on a loaded machine
stall at its first step: the step waits for exactly that command, sent once.) An
empty ``controller`` obeys anyone (a vehicle plugged into another stack).

An adapter around `cfc_core.vehicle_core.VehicleCore`: the command callback stores, a
step advances the core to the node's time, the node publishes the core's sample. Time
comes only from the node's clock, so with ``use_sim_time`` the model advances with
``/clock``. Each timer tick integrates as many fixed steps of 1/update_rate as the clock
moved since the last one, so a late tick does not slow simulated time down.

With ``stall_windows`` (the experiment's ``faults``: cfc-run sets it, at start in
lockstep, as the leader starts in real time) the commands of those instants are taken
(the lockstep step still gets its answer) but not applied, so the vehicle brakes once
the last applied one times out, as on a lost controller (`cfc_core.vehicle_core`).

With ``wait_for_readers`` (cfc-run sets it to the run's readers of the odometry, the
recorder among them), a real-time vehicle publishes its first state only once that many
subscriptions have matched its odometry: a message sent before a subscription matched
is not delivered to it, and the bag would miss the vehicle's first states.

With ``lockstep`` (`cfc_bringup.lockstep_clock`) there is no timer: each ``/clock`` step
integrates from the previous instant to the new one with the command that answered the
previous state (stamped with that instant; the step waits for it) and publishes. It
sends no acknowledgement: the monitor's, which waits for every vehicle's odometry of the
instant, says the step is done.
"""

import sys

from cfc_common.conversions import stamp_to_ns
from cfc_common.lockstep import CLOCK_QOS, declare_lockstep
from cfc_common.messages import (PLAIN, serialized, static_transform_message,
                                 transform_message, vehicle_state_message)
from cfc_common.node_main import run_node
from cfc_common.odometry_wire import OdometryWriter
from cfc_common.qos import data_qos, TF_STATIC_QOS
from cfc_common.ros_parameters import (declare_dataclass, declare_diagnostics_rate,
                                       declare_tf_rate, declare_value, descriptor)
from cfc_common.status import ERROR, OK, StatusReporter, WAITS_KEY, WARN
from cfc_common.topics import (CLOCK_TOPIC, command_intruders, command_topic, odom_topic,
                               TF_STATIC_TOPIC, TF_TOPIC, UNKNOWN_NAME,
                               vehicle_state_topic)
from cfc_core.frames import start_frame
from cfc_core.parameters import VehicleParameters
from cfc_core.vehicle_core import (COMMAND_TIMEOUT, MAX_CATCH_UP_STEPS, stall_pairs,
                                   VehicleCore)
from cfc_msgs.msg import VehicleCommand, VehicleState
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as WallClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from tf2_msgs.msg import TFMessage

NODE_NAME = 'vehicle_sim'
HOLD_RETRY_PERIOD = 0.05  # [s, wall] between looks at a held command's publishers


class VehicleSimNode(Node):
    """Integrates the vehicle model (`cfc_core.model`) at a fixed rate."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        params = declare_dataclass(self, VehicleParameters)
        update_rate = declare_value(
            self, 'update_rate', 100.0, 'Integration and publishing rate [Hz]; step = 1/rate.',
            (1.0, 10000.0))
        command_timeout = declare_value(
            self, 'command_timeout', COMMAND_TIMEOUT,
            'Without a valid command for this long [s], the vehicle brakes to rest.',
            (1e-3, 3600.0))
        self.name = self.get_namespace().strip('/') or self.get_name()
        self.wait_for_readers = declare_value(
            self, 'wait_for_readers', 0,
            'In real time, publish the first state only once this many subscriptions have '
            'matched the odometry (cfc-run: every reader, the recorder among them).',
            (0, 10000))
        self.waiting_logged = False
        self.controller = declare_value(
            self, 'controller', '',
            'Fully qualified name of the only node whose commands the vehicle obeys '
            "(e.g. /f1/follower); empty: anyone's.")
        self.command_topic = command_topic(self.name)
        self.publishers_seen = None  # publishers of the command topic when last looked
        self.intruders = ()
        self.unnamed = False  # a publisher whose node's name the graph does not know yet
        self.rejected_commands = 0
        self.held = None  # (received ns, message): a command whose publisher is not named yet
        start = (declare_value(self, 'initial_x', 0.0, 'Initial x of the rear axle [m], map.'),
                 declare_value(self, 'initial_y', 0.0, 'Initial y of the rear axle [m], map.'),
                 declare_value(self, 'initial_yaw', 0.0, 'Initial heading [rad], map.'))
        # map -> <v>/odom: the start pose (REP-105), the frame of the odometry's pose.
        self.origin = start_frame(*start)
        publish_map_odom = declare_value(
            self, 'publish_map_odom', True,
            'Publish map -> <v>/odom (the start pose) on /tf_static; false when a '
            'localiser owns that transform.')
        self.core = VehicleCore(
            params, *start,
            dt_ns=int(round(1e9 / update_rate)), command_timeout=command_timeout,
            diagnostics_rate=declare_diagnostics_rate(self), tf_rate=declare_tf_rate(self))

        self._declare_stalls()
        self.lockstep = declare_lockstep(self)
        qos = data_qos(self.lockstep)
        self.create_subscription(VehicleCommand, command_topic(self.name), self._on_command,
                                 qos)
        self.odom_pub = self.create_publisher(Odometry, odom_topic(self.name), qos)
        self.write_odometry = OdometryWriter(self.name, self.origin)
        self.state_pub = self.create_publisher(VehicleState, vehicle_state_topic(self.name),
                                               qos)
        # reliable, volatile, depth 100: tf2_ros's DynamicBroadcasterQoS
        self.tf_pub = self.create_publisher(TFMessage, TF_TOPIC, qos)
        if publish_map_odom:  # latched; stamped 0 in lockstep, as the path: every run alike
            self.static_pub = self.create_publisher(TFMessage, TF_STATIC_TOPIC, TF_STATIC_QOS)
            self.static_pub.publish(static_transform_message(
                self.name, start, 0 if self.lockstep else self.get_clock().now().nanoseconds))
        if not self.lockstep:
            self.create_timer(self.core.dt, self._on_timer)
        else:
            self.pending = None  # [ns] of a /clock step waiting for its command
            self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        # A command held while the graph does not name its publisher yet is judged again
        # on this wall-clock timer (in lockstep no other callback might come: the step
        # waits for that very command).
        self.create_timer(HOLD_RETRY_PERIOD, self._retry_held,
                          clock=WallClock(clock_type=ClockType.STEADY_TIME))
        self.status = StatusReporter(self, self.name, self._assess)
        self.get_logger().info(
            f'simulating {self.name} at {update_rate:g} Hz, '
            f'R_min {params.min_turning_radius:.3f} m')

    def _declare_stalls(self):
        """
        Declare ``stall_windows``: the scheduled faults, [start, end, ...] of its clock [s].

        Set at start (lockstep: the times from the leader's start are the stamps) or while
        the run goes (real time: cfc-run sets them as the leader starts); a set replaces
        the windows, checked by `stall_pairs` (refused with the reason otherwise).
        """
        self.declare_parameter('stall_windows', [0.0, 0.0], descriptor(
            "Scheduled stalls [start, end, ...] of the node's clock [s]: commands of "
            'these instants are not applied, so the vehicle brakes as on a command '
            'timeout ([0, 0]: none).'))
        self.core.set_stalls(stall_pairs(self.get_parameter('stall_windows').value))

        def on_set(parameters):
            for parameter in parameters:
                if parameter.name == 'stall_windows':
                    try:
                        self.core.set_stalls(stall_pairs(parameter.value))
                    except (TypeError, ValueError) as error:
                        return SetParametersResult(successful=False, reason=str(error))
                    self.get_logger().info(f'stall windows {list(parameter.value)}')
            return SetParametersResult(successful=True)

        self.add_on_set_parameters_callback(on_set)

    def _assess(self):
        """Return the vehicle's level, message and key values for /diagnostics."""
        core = self.core
        values = {'speed [m/s]': f'{core.state[3]:.3f}',
                  'dropped commands': core.dropped_commands,
                  'ignored commands': self.rejected_commands,
                  'stalled commands': core.stalled_commands,
                  'controller': self.controller or '(anyone)'}
        if self.lockstep:
            values[WAITS_KEY] = self._lockstep_wait()
        if self.intruders:
            return (ERROR, f'ignoring every command: {", ".join(self.intruders)} also '
                           f'publish on {self.command_topic}', values)
        missing = 0 if self.lockstep else self._readers_missing()
        if missing:
            return OK, (f'waiting for {missing} of {self.wait_for_readers} readers of '
                        f'{odom_topic(self.name)}'), values
        if core.t_ns is not None and core.stalled(core.t_ns):
            return WARN, 'stalled (a scheduled fault): applying no command', values
        if core.timed_out:
            return WARN, 'no valid command in command_timeout: braking to rest', values
        if core.dropped_commands:
            return WARN, f'dropped {core.dropped_commands} non-finite commands', values
        return OK, 'following its commands', values

    def _lockstep_wait(self):
        """Return what the vehicle's next lockstep step waits for ('' when nothing)."""
        if self.pending is None:
            return ''
        if self.held is not None:
            return (f'the graph to name the publisher of its command of '
                    f'{self.core.t_ns * 1e-9:.2f} s on {self.command_topic}')
        return (f'its command of {self.core.t_ns * 1e-9:.2f} s on {self.command_topic} '
                f'(for the step to {self.pending * 1e-9:.2f} s)')

    def _authorised(self):
        """
        Return whether only the assigned controller publishes commands to this vehicle.

        None while a publisher's node is not named on the graph yet (discovery tells a
        publisher before the name of its node, and on a busy machine that takes a
        while): its command is held, not obeyed and not refused, until the graph says.
        """
        if not self.controller:
            return True
        count = self.count_publishers(self.command_topic)
        # Look again when someone came or went, or while a newcomer's name is not known
        # yet (the graph knows a publisher before the name of its node).
        if count != self.publishers_seen or self.unnamed:
            self.publishers_seen = count
            publishers = self.get_publishers_info_by_topic(self.command_topic)
            self.unnamed = any(info.node_name == UNKNOWN_NAME for info in publishers)
            intruders = command_intruders(publishers, self.controller)
            before, self.intruders = self.intruders, intruders
            if intruders and intruders != before:
                self.get_logger().error(
                    f'{self.command_topic} has publishers other than {self.controller}: '
                    f'{", ".join(intruders)}; ignoring every command until they leave')
            elif before and not intruders:
                self.get_logger().info(f'{", ".join(before)} left {self.command_topic}: '
                                       f'obeying {self.controller} again')
        if self.intruders:
            return False
        return None if self.unnamed else True

    def _on_command(self, message):
        self.status.heard()
        received = self.get_clock().now().nanoseconds
        self._judge(received, message)

    def _retry_held(self):
        if self.held is not None:
            self._judge(*self.held)

    def _judge(self, received_ns, message):
        """Obey, hold or ignore one command, as its publishers allow."""
        authorised = self._authorised()
        if authorised is None:
            if self.held is None:
                self.get_logger().info(f'holding a command until the graph names every '
                                       f'publisher of {self.command_topic}')
            self.held = (received_ns, message)  # the latest one
            return
        self.held = None
        if not authorised:
            self.rejected_commands += 1
            self.get_logger().error(
                f'ignored a command: {", ".join(self.intruders)} also publish on '
                f'{self.command_topic} ({self.rejected_commands} ignored so far)',
                throttle_duration_sec=1.0)
            return
        # In lockstep the command's own stamp is its time: no race with /clock.
        t_ns = stamp_to_ns(message.header.stamp) if self.lockstep else received_ns
        if not self.core.take_command(t_ns, message.throttle_force, message.steering_angle):
            self.get_logger().warning(
                f'dropped a command with a non-finite field '
                f'({self.core.dropped_commands} so far)', throttle_duration_sec=1.0)
            return
        if self.lockstep:
            self._lockstep_step()

    def _on_clock(self, message):
        now = stamp_to_ns(message.clock)
        core = self.core
        if core.started and now <= core.t_ns:
            return  # a resent /clock of a step already done
        self.pending = now
        self._lockstep_step()

    def _lockstep_step(self):
        """Do the pending /clock step once the command for the previous instant is in."""
        if self.pending is None or not self.core.lockstep_to(self.pending):
            return
        self.pending = None
        self._publish()

    def _readers_missing(self):
        """Return how many of ``wait_for_readers`` have not matched the odometry yet."""
        if self.core.started or not self.wait_for_readers:
            return 0
        missing = max(self.wait_for_readers - self.odom_pub.get_subscription_count(), 0)
        if missing and not self.waiting_logged:
            self.waiting_logged = True
            self.get_logger().info(f'holding its first state until {self.wait_for_readers} '
                                   f'subscriptions match {odom_topic(self.name)}')
        return missing

    def _on_timer(self):
        if self._readers_missing():
            return
        publish, skipped = self.core.follow_clock(self.get_clock().now().nanoseconds)
        if skipped:
            self.get_logger().warning(
                f'{(skipped + MAX_CATCH_UP_STEPS) * self.core.dt:.3f} s since the last '
                f'step: skipping all but {MAX_CATCH_UP_STEPS} steps', throttle_duration_sec=5.0)
        if publish:
            self._publish()

    def _publish(self):
        self.status.step()
        sample = self.core.sample()
        self.odom_pub.publish(self.write_odometry(sample))
        if self.core.diagnostics_due():
            self.state_pub.publish(serialized(vehicle_state_message(sample, self.name, PLAIN)))
        if self.core.tf_due():
            self.tf_pub.publish(serialized(transform_message(sample, self.name, self.origin,
                                                             PLAIN)))


def main(args=None):
    return run_node(VehicleSimNode, 'vehicle_sim', args)


if __name__ == '__main__':
    sys.exit(main())
