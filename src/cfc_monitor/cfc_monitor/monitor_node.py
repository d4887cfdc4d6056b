"""
The formation monitor: every vehicle's pose in, the formation's energy and markers out.

========  ===========================  ==============================================
 dir       topic                        type, QoS
========  ===========================  ==============================================
 in        ``/<vehicle>/pose``          geometry_msgs/PoseStamped, every vehicle
 in        ``/<leader>/path``           nav_msgs/Path, transient local (for markers)
 out       ``/formation/energy``        cfc_msgs/FormationEnergy, reliable, depth 100
 out       ``/formation/markers``       visualization_msgs/MarkerArray, reliable, depth 10
========  ===========================  ==============================================

An adapter around `cfc_core.monitor_core.MonitorCore`: the energy is computed once per
leader pose, from every vehicle's pose extrapolated to that pose's stamp; markers of
such an instant go out at ``marker_rate`` of simulated time (judged on the stamps, so
the same in real time and in lockstep), the path marker once a second. With
``lockstep`` (`cfc_bringup.lockstep_clock`) the energy at a leader pose waits until
every vehicle's pose of that instant is in, and the step is then acknowledged.
"""

from cfc_common.conversions import pose_of
from cfc_common.lockstep import declare_lockstep
from cfc_common.markers import formation_markers
from cfc_common.messages import energy_message, path_points, time_message
from cfc_common.node_main import run_node
from cfc_common.qos import data_qos, LATCHED_QOS, MARKER_QOS
from cfc_common.ros_parameters import (declare_dataclass, declare_required_file,
                                       declare_value)
from cfc_common.topics import ENERGY_TOPIC, MARKERS_TOPIC, path_topic, pose_topic
from cfc_core.formation import load_formation
from cfc_core.monitor_core import DEFAULT_MARKER_RATE, MonitorCore
from cfc_core.parameters import VehicleParameters
from cfc_msgs.msg import FormationEnergy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

NODE_NAME = 'formation_monitor'


class MonitorNode(Node):
    """Publishes the formation's potential energy (seed eq. 4-42) and its markers."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.formation = load_formation(declare_required_file(
            self, 'formation_file', 'Path of the formation YAML file'))
        self.vehicle = declare_dataclass(self, VehicleParameters)
        marker_rate = declare_value(self, 'marker_rate', DEFAULT_MARKER_RATE,
                                    'Rate of the marker arrays [Hz]; 0 sends none.',
                                    (0.0, 1000.0))
        self.lockstep = declare_lockstep(self)
        self.core = MonitorCore(self.formation, marker_rate)
        for name in self.formation.vehicles:
            self.create_subscription(
                PoseStamped, pose_topic(name),
                lambda message, name=name: self._on_pose(name, message),
                data_qos(self.lockstep is not None, realtime=10))
        self.create_subscription(Path, path_topic(self.formation.leader), self._on_path,
                                 LATCHED_QOS)
        self.energy_pub = self.create_publisher(FormationEnergy, ENERGY_TOPIC,
                                                data_qos(self.lockstep is not None))
        self.marker_pub = self.create_publisher(
            MarkerArray, MARKERS_TOPIC, data_qos(self.lockstep is not None, realtime=MARKER_QOS))
        self.get_logger().info(
            f'monitoring {self.formation.name}: {len(self.formation.vehicles)} vehicles, '
            f'{len(self.formation.edges)} edges')

    def _on_path(self, message):
        self.core.take_path(path_points(message))

    def _on_pose(self, name, message):
        if not self.core.take_pose(name, *pose_of(message)):
            self.get_logger().warning(f'dropped a non-finite or implausible pose of {name} '
                                      f'({self.core.dropped_poses} so far)',
                                      throttle_duration_sec=1.0)
            return
        step = self.core.poll(gated=self.lockstep is not None)
        if step is None:
            return
        self.energy_pub.publish(energy_message(step))
        if step.markers is not None:
            self.marker_pub.publish(formation_markers(step, self.formation, self.vehicle))
        if self.lockstep is not None:
            self.lockstep.ack(time_message(step.t_ns))


def main(args=None):
    return run_node(MonitorNode, 'formation_monitor', args)
