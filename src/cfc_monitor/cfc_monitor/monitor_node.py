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

The energy is computed with the follower package's formation model (`cfc_follower.energy`),
once per leader pose, from every vehicle's pose extrapolated to that pose's stamp. Markers
of such an instant go out at ``marker_rate`` of simulated time (judged on the stamps, so
the same in real time and in lockstep); the path marker once a second. With
``lockstep`` (`cfc_vehicle_sim.lockstep`) the energy at a leader pose waits until every
vehicle's pose of that instant is in, and the step is then acknowledged.
"""

from cfc_follower.energy import formation_energy
from cfc_follower.formation import load_formation
from cfc_follower.pose_track import PoseTrack
from cfc_msgs.msg import EdgeState, FormationEnergy
from cfc_vehicle_sim.conversions import planar_pose, stamp_to_seconds
from cfc_vehicle_sim.lockstep import declare_lockstep
from cfc_vehicle_sim.node_main import run_node
from cfc_vehicle_sim.parameters import VehicleParameters
from cfc_vehicle_sim.qos import data_qos
from cfc_vehicle_sim.ros_parameters import (declare_dataclass, declare_required_file,
                                            declare_value)
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from .markers import path_marker, springs_marker, vehicle_marker

NODE_NAME = 'formation_monitor'
PATH_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The path marker is sent this often [s]: a viewer that joins late still gets it.
PATH_MARKER_PERIOD = 1.0


class MonitorNode(Node):
    """Publishes the formation's potential energy (seed eq. 4-42) and its markers."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.formation = load_formation(declare_required_file(
            self, 'formation_file', 'Path of the formation YAML file'))
        self.vehicle = declare_dataclass(self, VehicleParameters)
        marker_rate = declare_value(self, 'marker_rate', 10.0,
                                    'Rate of the marker arrays [Hz]; 0 sends none.',
                                    (0.0, 1000.0))
        self.marker_period = 1.0 / marker_rate if marker_rate > 0.0 else None
        self.lockstep = declare_lockstep(self)
        self.tracks = {name: PoseTrack() for name in self.formation.vehicles}
        self.dropped_poses = 0
        self.path_points = []
        self.pending = None  # the leader pose stamp whose energy is still to compute
        self.last_marker = None  # [s] stamp of the last marker array
        self.last_path_marker = None  # [s] stamp of the last path marker
        for name in self.formation.vehicles:
            self.create_subscription(
                PoseStamped, f'/{name}/pose',
                lambda message, name=name: self._on_pose(name, message),
                data_qos(self.lockstep is not None, realtime=10))
        self.create_subscription(Path, f'/{self.formation.leader}/path', self._on_path,
                                 PATH_QOS)
        self.energy_pub = self.create_publisher(FormationEnergy, '/formation/energy',
                                                data_qos(self.lockstep is not None))
        self.marker_pub = self.create_publisher(MarkerArray, '/formation/markers', 10)
        self.get_logger().info(
            f'monitoring {self.formation.name}: {len(self.formation.vehicles)} vehicles, '
            f'{len(self.formation.edges)} edges')

    def _on_path(self, message):
        self.path_points = [(p.pose.position.x, p.pose.position.y) for p in message.poses]
        self.last_path_marker = None

    def _on_pose(self, name, message):
        if not self.tracks[name].update(*planar_pose(message)):
            self.dropped_poses += 1
            self.get_logger().warning(f'dropped a non-finite or implausible pose of {name} '
                                      f'({self.dropped_poses} so far)',
                                      throttle_duration_sec=1.0)
            return
        if name == self.formation.leader:
            self.pending = message.header.stamp
        if self.pending is None:
            return
        t = stamp_to_seconds(self.pending)
        tracks = self.tracks.values()
        if self.lockstep is None:
            ready = all(track.known for track in tracks)
        else:
            ready = all(track.known and track.stamp >= t for track in tracks)
        if ready:
            stamp, self.pending = self.pending, None
            self._publish_energy(stamp, t)
            if self.lockstep is not None:
                self.lockstep.ack(stamp)

    def _publish_energy(self, stamp, t):
        leader_heading = self.tracks[self.formation.leader].heading
        positions = {name: track.position_at(t) for name, track in self.tracks.items()}
        energy = formation_energy(self.formation, positions, leader_heading)
        message = FormationEnergy()
        message.header.stamp = stamp
        message.header.frame_id = 'map'
        message.potential_energy = float(energy.potential_energy)
        message.torsional_energy = float(energy.torsional_energy)
        message.edges = [EdgeState(vehicle_a=e.a, vehicle_b=e.b, length=float(e.length),
                                   desired_length=float(e.desired_length),
                                   free_length_error=float(e.free_length_error),
                                   potential_energy=float(e.potential_energy))
                         for e in energy.edges]
        message.dropped_poses = self.dropped_poses
        self.energy_pub.publish(message)
        if self.marker_period is not None and (
                self.last_marker is None or t - self.last_marker >= self.marker_period - 1e-9
                or t < self.last_marker):
            self.last_marker = t
            # The markers show this instant: no second computation of the same lengths.
            self._publish_markers(stamp, t, positions, energy)

    def _publish_markers(self, stamp, t, positions, energy):
        markers = MarkerArray()
        for index, name in enumerate(self.formation.vehicles):
            x, y = positions[name]
            markers.markers.append(vehicle_marker(
                stamp, index, name, float(x), float(y), float(self.tracks[name].heading),
                self.vehicle.wheelbase, self.vehicle.body_width,
                name == self.formation.leader))
        markers.markers.append(springs_marker(stamp, [
            (positions[e.a], positions[e.b], e.free_length_error / e.desired_length)
            for e in energy.edges]))
        if self.path_points and (self.last_path_marker is None or not
                                 0.0 <= t - self.last_path_marker < PATH_MARKER_PERIOD):
            markers.markers.append(path_marker(stamp, self.path_points))
            self.last_path_marker = t
        self.marker_pub.publish(markers)


def main(args=None):
    return run_node(MonitorNode, 'formation_monitor', args)
