"""The monitor node in-process: states in, the formation's energy and markers out."""

import math
import os

from cfc_common.markers import strain_color
from cfc_core.formation import load_formation
from cfc_monitor.monitor_node import MonitorNode
from cfc_msgs.msg import FormationEnergy
from helpers.ros_harness import Harness
from nav_msgs.msg import Odometry
import pytest
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker, MarkerArray

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WEDGE5 = os.path.join(TOP, 'config', 'formations', 'wedge5.yaml')


@pytest.fixture
def harness(ros_domain):
    h = Harness(ros_domain)
    h.monitor = h.add(MonitorNode(context=h.context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('formation_file', value=WEDGE5),
        Parameter('diagnostics_rate', value=100.0)]))
    h.energies = h.collect(FormationEnergy, '/formation/energy')
    h.markers = h.collect(MarkerArray, '/formation/markers')
    h.formation = load_formation(WEDGE5)
    h.pubs = {n: h.probe.create_publisher(Odometry, f'/{n}/odom', 10)
              for n in h.formation.vehicles}
    h.spin_until(lambda: all(h.probe.count_subscribers(f'/{n}/odom') > 0 for n in h.pubs),
                 timeout=30.0)  # discovery takes seconds on a loaded machine
    yield h
    h.close()


def publish_poses(h, positions, yaw):
    count = len(h.energies)
    h.set_clock(h.now_ns + 10_000_000)
    # Followers first: the leader's state triggers the computation.
    for name in [*h.formation.followers, h.formation.leader]:
        h.pubs[name].publish(h.odometry(name, *positions[name], yaw))
        if name != h.formation.leader:
            h.spin_until(lambda name=name: h.monitor.core.tracks[name].known
                         and h.monitor.core.tracks[name].stamp == h.now_ns * 1e-9)
    h.spin_until(lambda: len(h.energies) > count)
    return h.energies[-1]


def test_energy_is_zero_in_formation_and_eq_4_42_when_stretched(harness):
    places = harness.formation.world_positions(3.0, -2.0, 0.5)
    energy = publish_poses(harness, places, 0.5)
    assert energy.potential_energy == pytest.approx(0.0, abs=1e-18)
    assert energy.torsional_energy == pytest.approx(0.0, abs=1e-18)
    assert [(e.vehicle_a, e.vehicle_b) for e in energy.edges] == [
        (e.a, e.b) for e in harness.formation.edges]
    moved = dict(places)
    moved['f4'] = (places['f4'][0], places['f4'][1] - 1.0)  # f4 straight out: 2 edges
    energy = publish_poses(harness, moved, 0.5)
    expected = 0.0
    for edge in harness.formation.edges:
        length = ((moved[edge.a][0] - moved[edge.b][0]) ** 2
                  + (moved[edge.a][1] - moved[edge.b][1]) ** 2) ** 0.5
        expected += 0.5 * edge.spring_constant * (edge.desired_length - length) ** 2
    assert energy.potential_energy == pytest.approx(expected, rel=1e-9)
    # f4 1 m out of its place (-8.66, -5) turned by 0.5: two of the six edges strained.
    by_pair = {(e.vehicle_a, e.vehicle_b): e for e in energy.edges}
    strained = {pair for pair, e in by_pair.items() if abs(e.free_length_error) > 1e-9}
    assert strained == {('f4', 'f2'), ('f3', 'f4')}
    # f3-f4, 10 m along the body's y: 1 m in world -y at heading 0.5 adds cos 0.5 to it.
    stretched = math.hypot(10.0 + math.cos(0.5), math.sin(0.5))
    assert by_pair[('f3', 'f4')].length == pytest.approx(stretched, rel=1e-6)
    assert by_pair[('f3', 'f4')].free_length_error == pytest.approx(10.0 - stretched,
                                                                    rel=1e-5)
    assert expected > 0.5 * (10.0 - stretched) ** 2  # the other edge adds to it


def test_markers_show_every_vehicle_and_spring(harness):
    # The markers are a diagnostic at 100 Hz here: they come with the step's energy.
    publish_poses(harness, harness.formation.world_positions(0.0, 0.0, 0.0), 0.0)
    harness.spin_until(lambda: len(harness.markers) > 0, timeout=30.0)
    assert len(harness.markers) == 1 and len(harness.energies) == 1
    array = harness.markers[-1]
    boxes = [m for m in array.markers if m.ns == 'vehicles']
    springs = [m for m in array.markers if m.ns == 'springs']
    assert len(boxes) == 5 and all(m.type == Marker.CUBE for m in boxes)
    assert len(springs) == 1 and len(springs[0].points) == 2 * len(harness.formation.edges)


def test_strain_colours():
    assert strain_color(0.0).g == 1.0 and strain_color(0.0).r == 0.0
    assert strain_color(-0.5).r == 1.0  # stretched: red
    assert strain_color(0.5).b == 1.0  # compressed: blue
