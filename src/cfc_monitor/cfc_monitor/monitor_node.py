"""
The formation monitor: every vehicle's state in, the formation's energy and markers out.

========  ===========================  ==============================================
 dir       topic                        type, QoS
========  ===========================  ==============================================
 in        ``/<vehicle>/odom``          nav_msgs/Odometry, every vehicle (in ``<v>/odom``)
 in        ``/tf_static``               tf2_msgs/TFMessage, latched: map -> each ``<v>/odom``
 in        ``/<leader>/path``           nav_msgs/Path, transient local (for markers)
 out       ``/formation/energy``        cfc_msgs/FormationEnergy, reliable, depth 100
 out       ``/formation/markers``       visualization_msgs/MarkerArray, reliable, depth 10,
                                        at ``diagnostics_rate``
 out       ``/obstacles``               cfc_msgs/ObstacleArray, latched: once at start,
                                        from ``obstacles_file`` (empty without one)
 in        ``/obstacles``               the latest, its own or another node's (for the
                                        repulsion energy and the markers)
 out       ``/formation/transition``    cfc_msgs/FormationChange, latched (depth 100):
                                        every change the service accepts
 service   ``/formation/change``        cfc_msgs/ChangeFormation: change the formation
                                        while driving (SPEC section 9)
========  ===========================  ==============================================

A change request names a formation (a file, or a name in ``formations_folder``, by
default the folder of ``formation_file``) and a transition time; it is refused, with the
reason in the response and nothing changed, when the file is bad, the vehicles or the
leader differ, the transition is not > 0, its start is before the monitor's latest
instant, or it would overlap a change under way or scheduled. An accepted change goes to
the monitor's own schedule and to every follower on ``/formation/transition``.

An adapter around `cfc_core.monitor_core.MonitorCore` (the odometry taken as its CDR
bytes, `cfc_common.odometry_wire`): the energy is computed once per leader state, from
every vehicle's pose moved along its measured velocity to that state's stamp; markers
are a diagnostic (`cfc_core.diagnostics`, judged on the stamps, so the same in real time
and in lockstep), the path marker once a second. With ``lockstep``
(`cfc_bringup.lockstep_clock`) the energy at a leader state waits until every vehicle's
state of that instant is in, and the step is then acknowledged: the lockstep clock's one
acknowledgement per step, since the monitor having every state of the instant means
every vehicle has done its step. The first step also waits for the leader's path, which
the markers draw (beside stress-ng the latched path once came after the first steps, and
every marker of that run differed from the direct engine's).

A message with a non-finite or out-of-range field (an obstacle's radius not finite or
not > 0, a non-finite position, a path point, a state) is dropped whole and counted per
topic (`cfc_common.conversions`, the rules of the start-up checks): the monitor keeps
the last good value, and its /diagnostics is WARN naming the topic.
"""

import os

from cfc_common.conversions import checked_path, DroppedInputs, obstacles_of, stamp_to_ns
from cfc_common.lockstep import Acknowledger, declare_lockstep
from cfc_common.map_odometry import MapOdometry
from cfc_common.markers import formation_markers
from cfc_common.messages import (change_message, energy_message, obstacles_message,
                                 path_points, PLAIN, serialized)
from cfc_common.node_main import run_node
from cfc_common.qos import CHANGES_QOS, data_qos, LATCHED_QOS, MARKER_QOS, OBSTACLES_QOS
from cfc_common.ros_parameters import (declare_dataclass, declare_diagnostics_rate,
                                       declare_formation_constants, declare_required_file,
                                       declare_value)
from cfc_common.status import OBSTACLE_SETS_KEY, OK, StatusReporter, WARN
from cfc_common.topics import (CHANGE_SERVICE, ENERGY_TOPIC, MARKERS_TOPIC, OBSTACLES_TOPIC,
                               odom_topic, path_topic, TRANSITION_TOPIC)
from cfc_core.formation import formation_file, load_formation, load_formation_text
from cfc_core.formation_change import time_text
from cfc_core.monitor_core import MonitorCore
from cfc_core.obstacles import load_obstacles
from cfc_core.parameters import VehicleParameters
from cfc_msgs.msg import FormationChange, FormationEnergy, ObstacleArray
from cfc_msgs.srv import ChangeFormation
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

NODE_NAME = 'formation_monitor'


class MonitorNode(Node):
    """Publishes the formation's potential energy (seed eq. 4-42) and its markers."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        # The formation's constants may be set while the run goes: the energy of the next
        # instant uses them.
        path = declare_required_file(self, 'formation_file', 'Path of the formation YAML file')
        self.formation = declare_formation_constants(self, load_formation(path),
                                                     self._take_formation)
        self.formations_folder = declare_value(
            self, 'formations_folder', os.path.dirname(os.path.abspath(path)),
            'Folder of the formations a change may name (default: that of formation_file).')
        obstacles_file = declare_value(
            self, 'obstacles_file', '', 'Obstacles YAML file (cfc_core.obstacles); empty: none.')
        obstacles = load_obstacles(obstacles_file) if obstacles_file else ()
        self.vehicle = declare_dataclass(self, VehicleParameters)
        self.core = MonitorCore(self.formation, declare_diagnostics_rate(self), self.vehicle,
                                obstacles)
        lockstep = declare_lockstep(self)
        self.acknowledger = Acknowledger(self) if lockstep else None
        self.dropped = DroppedInputs()  # bad messages, per topic
        self.odometry = MapOdometry(self, self.dropped)
        for name in self.formation.vehicles:
            self.create_subscription(
                Odometry, odom_topic(name),
                self.odometry.reader(odom_topic(name),
                                     lambda state, name=name: self._on_state(name, state)),
                data_qos(lockstep, realtime=10), raw=True)
        self.create_subscription(Path, path_topic(self.formation.leader), self._on_path,
                                 LATCHED_QOS)
        self.energy_pub = self.create_publisher(FormationEnergy, ENERGY_TOPIC,
                                                data_qos(lockstep))
        self.marker_pub = self.create_publisher(
            MarkerArray, MARKERS_TOPIC, data_qos(lockstep, realtime=MARKER_QOS))
        # Stamped 0 in lockstep, like the path: the same in every run.
        self.create_publisher(ObstacleArray, OBSTACLES_TOPIC, OBSTACLES_QOS).publish(
            obstacles_message(obstacles, 0 if lockstep else self.get_clock().now().nanoseconds))
        # The latest /obstacles, its own or another node's, as the followers take them.
        self.create_subscription(ObstacleArray, OBSTACLES_TOPIC, self._on_obstacles,
                                 OBSTACLES_QOS)
        self.lockstep = lockstep
        self.change_pub = self.create_publisher(FormationChange, TRANSITION_TOPIC, CHANGES_QOS)
        self.create_service(ChangeFormation, CHANGE_SERVICE, self._on_change)
        self.energy = None
        self.status = StatusReporter(self, '', self._assess)
        self.get_logger().info(
            f'monitoring {self.formation.name}: {len(self.formation.vehicles)} vehicles, '
            f'{len(self.formation.edges)} edges')

    def _take_formation(self, formation):
        self.core.set_formation(formation)  # refused (ValueError) once a change is accepted
        self.formation = formation

    def _dropped_message(self, topic):
        self.get_logger().warning(self.dropped.line(topic), throttle_duration_sec=1.0)

    def _on_obstacles(self, message):
        obstacles = self.dropped.take(OBSTACLES_TOPIC, obstacles_of, message)
        if obstacles is None:
            self._dropped_message(OBSTACLES_TOPIC)
            return
        self.core.set_obstacles(obstacles, stamp_to_ns(message.header.stamp))

    def _on_change(self, request, response):
        """Serve /formation/change: check, accept (and hand out), or refuse with the reason."""
        try:
            target, text = load_formation_text(
                formation_file(request.formation, self.formations_folder))
            change = self.core.request_change(target, request.start_time,
                                              request.transition_time,
                                              clock_stamps=not self.lockstep)
        except ValueError as error:
            response.accepted, response.message = False, str(error)
            self.get_logger().warning(f'refused a change to {request.formation!r}: {error}')
            return response
        sequence = len(self.core.schedule.changes)
        self.change_pub.publish(change_message(change, text, sequence))
        response.accepted = True
        response.start_time, response.end_time = change.start, change.end
        response.message = (f'changing to {target.name} from {time_text(change.start)} s '
                            f'to {time_text(change.end)} s (change {sequence})')
        self.get_logger().info(response.message)
        return response

    def _assess(self):
        """Return the monitor's level, message and key values for /diagnostics."""
        values = {'potential energy [J]': '-' if self.energy is None else f'{self.energy:.4f}',
                  'dropped states': self.core.dropped_poses, **self.dropped.values(),
                  OBSTACLE_SETS_KEY: self.core.obstacle_schedule.count}
        if self.dropped.counts:
            return WARN, self.dropped.warning(), values
        return OK, 'waiting for every state' if self.energy is None else 'monitoring', values

    def _on_path(self, message):
        topic = path_topic(self.formation.leader)
        points = self.dropped.take(topic, checked_path, path_points(message), topic)
        if points is None:
            self._dropped_message(topic)
            return
        self.core.take_path(points)
        if self.acknowledger is not None:
            self._step()  # a step may have waited for the path (lockstep)

    def _on_state(self, name, state):
        self.status.heard()
        if not self.core.take_state(name, *state):
            self.dropped.drop(odom_topic(name), 'a non-finite or implausible state')
            self.get_logger().warning(f'dropped a non-finite or implausible state of {name} '
                                      f'({self.core.dropped_poses} so far)',
                                      throttle_duration_sec=1.0)
            return
        self._step()

    def _step(self):
        """Publish the energy (and markers) of the pending instant once its inputs are in."""
        lockstep = self.acknowledger is not None
        step = self.core.poll(gated=lockstep, wait_for_path=lockstep)
        if step is None:
            return
        self.energy_pub.publish(serialized(energy_message(step, PLAIN)))
        self.energy = step.energy.potential_energy
        self.status.step()
        if step.markers is not None:
            self.marker_pub.publish(serialized(formation_markers(
                step, step.formation, self.vehicle, PLAIN, self.core.obstacles)))
        if self.acknowledger is not None:
            self.acknowledger.ack(step.t_ns)


def main(args=None):
    return run_node(MonitorNode, 'formation_monitor', args)
