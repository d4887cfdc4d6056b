"""
The message path of the nodes and the direct engine: plain classes, generated encoders.

Every message a builder of cfc_common makes is built twice, with rclpy's classes and with
the plain ones of `cfc_common.cdr`; the generated encoder's bytes must be as long as
``rclpy.serialization.serialize_message``'s, equal to them except in padding (rclpy leaves
its padding bytes uninitialised; the encoder writes zeros), and decode with rclpy to the
same rclpy message: odd and empty strings (alignment after them), empty and long sequences,
float32 colours.
"""

import math

from cfc_common import markers, messages
from cfc_common.cdr import encoder
from cfc_core.energy import EdgeState, FormationEnergy
from cfc_core.follower_core import FollowerStep
from cfc_core.forces import EdgeForces, FollowerForces
from cfc_core.formation import build_formation, generate_formation
from cfc_core.frames import IDENTITY, start_frame
from cfc_core.leader_core import LeaderStep
from cfc_core.monitor_core import MarkerFrame, MonitorStep
from cfc_core.obstacles import ObstacleForce
from cfc_core.parameters import VehicleParameters
from cfc_core.path import generate_path
from cfc_core.vehicle_core import VehicleSample
from cfc_core.vehicle_repulsion import VehicleForce
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

PLAIN = messages.PLAIN
SAMPLE = VehicleSample(t_ns=12_345_678_901, x=1.25, y=-3.5, yaw=0.7, speed=2.4,
                       steering_angle=-0.1, yaw_rate=0.03, steering_rate=0.5,
                       commanded_throttle_force=12.0, throttle_force=11.5,
                       friction_force=1.2, generalized_mass=10.3, command_timed_out=True,
                       dropped_commands=3)


def follower_step(edges, obstacles=(), vehicles=()):
    forces = FollowerForces(
        edges=[EdgeForces(name, np.array([1.0, -2.0]), np.array([0.5, 0.25]),
                          np.array([-0.125, 3.0])) for name in edges],
        resultant=np.array([4.5, -1.5]),
        obstacles=tuple(ObstacleForce(index, 0.25 * index, (1.5, -0.5), 0.1)
                        for index in obstacles),
        vehicles=tuple(VehicleForce(name, -0.05 + len(name), (-2.0, 0.75), 0.2)
                       for name in vehicles))
    return FollowerStep(t_ns=10_000_000, throttle_force=3.0, steering_angle=0.2,
                        forces=forces, desired_speed=2.5, desired_heading=-0.3,
                        dropped_poses=7, stale=(), stale_before=None, non_finite=False,
                        diagnostics=True)


def energy_step(names, markers_on):
    edges = [EdgeState(a, b, 5.0 + i, 5.0, -i * 0.01, 0.5 * i) for i, (a, b) in
             enumerate(names)]
    energy = FormationEnergy(potential_energy=1.5, torsional_energy=0.25, edges=edges,
                             obstacle_energy=0.125, vehicle_energy=0.375)
    frame = None
    if markers_on:
        vehicles = sorted({n for pair in names for n in pair})
        frame = MarkerFrame({n: np.array([float(i), -float(i)]) for i, n in
                             enumerate(vehicles)}, {n: 0.1 * i for i, n in
                                                    enumerate(vehicles)},
                            [(0.0, 0.0), (1.5, 2.5), (3.0, -1.0)])
    return MonitorStep(t_ns=2_000_000_000, energy=energy, dropped_poses=1, markers=frame)


ORIGIN = start_frame(-4.0, 2.5, 0.75)  # map -> <v>/odom of a start off the origin
FORMATION = build_formation(generate_formation('wedge', 3))
PATH = generate_path([(0.0, 0.0), (30.0, 0.0), (30.0, 30.0)], 1.8)

CASES = {
    'clock': lambda t: messages.clock_message(1_500_000_000, t),
    'step acknowledgement': lambda t: messages.step_ack(20_000_000, '/formation_monitor', t),
    'odometry': lambda t: messages.odometry_message(SAMPLE, 'f1', ORIGIN, t),
    'odometry, long name': lambda t: messages.odometry_message(SAMPLE, 'follower_12', ORIGIN,
                                                               t),
    'transform': lambda t: messages.transform_message(SAMPLE, 'f1', ORIGIN, t),
    'static transform': lambda t: messages.static_transform_message(
        'follower_12', (12.0, -3.5, 2.75), 0, t),
    'vehicle state': lambda t: messages.vehicle_state_message(SAMPLE, 'leader', t),
    'command': lambda t: messages.command_message(30_000_000, -50.0, 0.35, t),
    'forces, one edge': lambda t: messages.formation_force_message(
        'f1', follower_step(['leader']), t),
    'forces, three edges': lambda t: messages.formation_force_message(
        'f12', follower_step(['leader', 'f1', 'f123'], obstacles=(0, 3),
                             vehicles=('f1', 'leader', 'f123')), t),
    'forces, no edge': lambda t: messages.formation_force_message('f1', follower_step([]), t),
    'progress': lambda t: messages.progress_message(LeaderStep(
        40_000_000, 1.0, 0.1, 12.5, 100.0, 0.125, -0.02, False, False, True), 'map', t),
    'path': lambda t: messages.path_message(PATH, 0, types=t),
    'energy': lambda t: messages.energy_message(energy_step(
        [('leader', 'f1'), ('f1', 'f2'), ('leader', 'f2')], False), t),
    'markers with the path': lambda t: markers.formation_markers(energy_step(
        [('leader', 'f1'), ('f1', 'f2'), ('leader', 'f2')], True), FORMATION,
        VehicleParameters(), t),
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_plain_messages_encode_to_the_bytes_rclpy_serializes(case):
    ros = CASES[case](messages.ROS)
    plain = CASES[case](PLAIN)
    expected = serialize_message(ros)
    encode = encoder(type(ros))
    data = encode(plain)
    assert len(data) == len(expected)
    # Compared as decoded (float32 fields are rounded either way).
    assert deserialize_message(data, type(ros)) == deserialize_message(expected, type(ros))
    differ = [i for i, (a, b) in enumerate(zip(data, expected)) if a != b]
    assert all(data[i] == 0 for i in differ), 'only padding may differ'
    assert encode(ros) == data  # the encoder reads rclpy's messages as well


def test_plain_classes_have_the_fields_defaults_and_constants_of_rclpy():
    marker = PLAIN.Marker()
    assert marker.LINE_STRIP == PLAIN.Marker.LINE_STRIP == 4
    assert marker.points == [] and marker.pose.orientation.w == 1.0
    odometry = PLAIN.Odometry()
    assert odometry.pose.covariance == (0.0,) * 36
    with pytest.raises(AttributeError):
        odometry.no_such_field = 1.0


def test_a_non_finite_value_is_encoded_as_rclpy_does():
    ros = messages.odometry_message(SAMPLE, 'f1', IDENTITY)
    plain = messages.odometry_message(SAMPLE, 'f1', IDENTITY, PLAIN)
    for message in (ros, plain):
        message.pose.pose.position.x, message.pose.pose.position.y = math.inf, math.nan
    decoded = deserialize_message(encoder(type(ros))(plain), type(ros))
    position = decoded.pose.pose.position
    assert position.x == math.inf and math.isnan(position.y)


def test_a_path_marker_is_of_its_points_made_once_for_the_same_list():
    stamp = messages.time_message(0, PLAIN)
    first = [(0.0, 0.0), (1.0, 2.0), (3.0, -1.5)]
    for types in (PLAIN, messages.ROS, PLAIN):
        a, b = (markers.path_marker(stamp, first, types) for _ in range(2))
        assert [(p.x, p.y, p.z) for p in a.points] == [(x, y, 0.0) for x, y in first]
        assert all(type(p) is types.Point for p in a.points)
        # the same Points again, in a list of each marker's own
        assert a.points is not b.points and all(p is q for p, q in zip(a.points, b.points))
    # another list (a new path): its points, though the first list had them before
    second = list(first)
    second[1] = (7.0, 7.0)
    assert [(p.x, p.y) for p in markers.path_marker(stamp, second, PLAIN).points] == second
