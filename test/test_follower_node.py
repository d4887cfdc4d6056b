"""The follower node in-process: states in, commands and force diagnostics out, staleness."""

import math
import os

from cfc_core.formation import load_formation
from cfc_follower.follower_node import FollowerNode
from cfc_msgs.msg import FormationForce, VehicleCommand
from helpers.ros_harness import Harness
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WEDGE3 = os.path.join(TOP, 'config', 'formations', 'wedge3.yaml')
PLACES = {'leader': (0.0, 0.0), 'f1': (-4.330127, 2.5), 'f2': (-4.330127, -2.5)}  # the file's
K, K_T, C = 1.0, 3.0, 0.2  # Table 5-2 on every edge of wedge3


def spec_forces_on_f1(f1, speeds=None, leader=(0.0, 0.0)):
    """
    SPEC section 4's forces on f1 at ``f1`` (the others in their places, leader heading 0).

    Written out here from the SPEC, apart from cfc_core.forces: the linear springs to the
    leader and to f2, the torsional spring on f1-leader, the dampers from the neighbours'
    speeds along +x (f1 at rest), the leader at ``leader``. Returns {neighbour: (spring,
    torsional, damper)}.
    """
    speeds = speeds or {}
    r_i = np.array(f1)
    at = dict(PLACES, leader=leader)
    out = {}
    for j in ('leader', 'f2'):
        edge = np.array(at[j]) - r_i
        length = np.linalg.norm(edge)
        unit = edge / length
        rest = math.dist(PLACES[j], PLACES['f1'])
        spring = K * (length - rest) * unit
        torsional = np.zeros(2)
        if j == 'leader':
            desired = np.subtract(PLACES['leader'], PLACES['f1'])
            desired = desired / np.linalg.norm(desired)
            angle = math.atan2(desired[0] * unit[1] - desired[1] * unit[0], desired @ unit)
            torsional = K_T * angle / length * np.array([-unit[1], unit[0]])
        rate = np.array([speeds.get(j, 0.0), 0.0]) @ unit
        out[j] = (spring, torsional, C * rate * unit)
    return out


class FollowerHarness(Harness):

    def __init__(self, domain, name='f1'):
        super().__init__(domain)
        self.follower = self.add(FollowerNode(
            context=self.context, namespace=name, parameter_overrides=[
                Parameter('use_sim_time', value=True),
                Parameter('diagnostics_rate', value=100.0),
                Parameter('formation_file', value=WEDGE3)]))
        self.state_pubs = {n: self.probe.create_publisher(Odometry, f'/{n}/odom', 10)
                           for n in ('leader', 'f2')}
        self.odom_pub = self.probe.create_publisher(Odometry, f'/{name}/odom', 10)
        self.commands = self.collect(VehicleCommand, f'/{name}/command')
        self.forces = self.collect(FormationForce, f'/{name}/formation_force')
        self.spin_until(lambda: self.probe.count_subscribers('/f1/odom') > 0
                        and self.probe.count_publishers('/f1/command') > 0,
                        timeout=30.0)  # discovery takes seconds on a loaded machine
        self.places = load_formation(WEDGE3).world_positions(10.0, 0.0, 0.0)

    def step(self, dt_ms=10, own_offset=(0.0, 0.0), neighbours=True, leader=None):
        """Advance the clock, publish the neighbours' states and the own odometry."""
        self.set_clock(self.now_ns + dt_ms * 1_000_000)
        if neighbours:
            for name, publisher in self.state_pubs.items():
                x, y = self.places[name]
                publisher.publish(leader if (leader and name == 'leader')
                                  else self.odometry(name, x, y))
            received = self.follower.core.dropped_poses
            self.spin_until(lambda: all(
                r is not None and r == self.now_ns
                for r in self.follower.core.last_receipt.values())
                or self.follower.core.dropped_poses > received)
        x, y = self.places['f1']
        odom = self.odometry('f1', x + own_offset[0], y + own_offset[1])
        count = len(self.commands)
        self.odom_pub.publish(odom)
        self.spin_until(lambda: len(self.commands) > count)
        return self.commands[-1]


@pytest.fixture
def harness(ros_domain):
    h = FollowerHarness(ros_domain)
    yield h
    h.close()


def test_in_formation_no_force_and_no_throttle(harness):
    harness.step()
    command = harness.step()
    force = harness.forces[-1]
    assert {edge.neighbour for edge in force.edges} == {'leader', 'f2'}
    assert abs(force.resultant.x) < 1e-9 and abs(force.resultant.y) < 1e-9
    assert command.throttle_force == pytest.approx(0.0, abs=1e-9)
    assert command.steering_angle == pytest.approx(0.0, abs=1e-9)
    assert force.header.frame_id == 'map' and force.vehicle == 'f1'


def test_behind_its_place_it_is_pulled_forward(harness):
    harness.step(own_offset=(-1.0, 0.0))
    command = harness.step(own_offset=(-1.0, 0.0))
    force = harness.forces[-1]
    expected = spec_forces_on_f1((PLACES['f1'][0] - 1.0, PLACES['f1'][1]))
    edges = {e.neighbour: e for e in force.edges}
    for name, (spring, torsional, damper) in expected.items():
        edge = edges[name]
        assert (edge.linear_spring.x, edge.linear_spring.y) == pytest.approx(spring, abs=1e-9)
        assert (edge.torsional_spring.x, edge.torsional_spring.y) == pytest.approx(
            torsional, abs=1e-9)
        assert (edge.damper.x, edge.damper.y) == (0.0, 0.0)  # everyone at rest
    resultant = sum(sum(forces) for forces in expected.values())
    # The stretched spring to the leader pulls forward: 0.89 m over its 5 m.
    assert resultant == pytest.approx([0.841, -0.435], abs=1e-3)
    assert (force.resultant.x, force.resultant.y) == pytest.approx(resultant, abs=1e-9)
    # v_d = k_p F + k_i int F dt (k_p = 0.7, k_i = 0.25, two steps of 10 ms at most), its
    # speed |v_d| (1 + cos e) / 2: the integral adds under 1 %.
    magnitude = np.linalg.norm(resultant)
    along = resultant[0] / magnitude
    assert force.desired_speed == pytest.approx(0.7 * magnitude * (1.0 + along) / 2.0,
                                                rel=0.01)
    # 0.6 m/s asked at rest: 150 N s/m of error, clamped to the full 50 N.
    assert command.throttle_force == 50.0


def test_dampers_take_the_neighbours_measured_speed_not_pose_differences(harness):
    harness.step()
    # In place, at rest, then the leader reports 1 m/s forward without having moved: a
    # velocity estimated from its poses would be zero, the measured one is not.

    def dampers(**step):
        harness.step(**step)
        harness.spin_until(lambda: harness.forces and
                           harness.forces[-1].header.stamp == harness.stamp())
        return {e.neighbour: e.damper for e in harness.forces[-1].edges}

    still = dampers()
    assert (still['leader'].x, still['leader'].y) == (0.0, 0.0)
    assert (still['f2'].x, still['f2'].y) == (0.0, 0.0)
    x, y = harness.places['leader']
    damper = dampers(leader=harness.odometry('leader', x, y, speed=1.0))
    # The leader is ahead: the edge to it lengthens at 1 m/s . L = 0.866 m/s, its damper
    # c d|L|/dt L pulls f1 along the edge: 0.2 0.866 (0.866, -0.5) = (0.15, -0.0866) N.
    # (Its state was made a step before the clock moved: the follower moves it 10 ms
    # along its velocity to its own instant, 1 cm forward.)
    expected = spec_forces_on_f1(PLACES['f1'], speeds={'leader': 1.0},
                                 leader=(0.01, 0.0))['leader'][2]
    assert expected == pytest.approx([0.15, -0.0866], abs=5e-4)
    assert (damper['leader'].x, damper['leader'].y) == pytest.approx(expected, abs=1e-9)
    assert (damper['f2'].x, damper['f2'].y) == (0.0, 0.0)


def test_stale_neighbours_brake_and_fresh_ones_resume(harness):
    for _ in range(3):
        harness.step(own_offset=(-1.0, 0.0))
    assert harness.commands[-1].throttle_force == 50.0  # behind its place, at rest
    steps = round(harness.follower.core.stale_timeout / 0.01)
    assert steps == 45
    for _ in range(steps):  # own odometry only, up to the timeout: still fresh
        command = harness.step(own_offset=(-1.0, 0.0), neighbours=False)
        assert command.throttle_force == 50.0
    command = harness.step(own_offset=(-1.0, 0.0), neighbours=False)
    assert command.throttle_force == -50.0
    assert harness.follower.core.stale == ('leader', 'f2')
    command = harness.step(own_offset=(-1.0, 0.0))
    assert command.throttle_force == 50.0
    assert harness.follower.core.stale == ()


def test_non_finite_poses_are_dropped_counted_and_never_reach_the_output(harness):
    harness.step()
    bad = harness.odometry('leader', math.nan, 0.0)
    harness.step(leader=bad)
    inf = harness.odometry('leader', 0.0, math.inf)
    harness.step(leader=inf)
    assert harness.follower.core.dropped_poses == 2
    for command in harness.commands:
        assert math.isfinite(command.throttle_force) and math.isfinite(command.steering_angle)
    for force in harness.forces:
        assert math.isfinite(force.resultant.x) and math.isfinite(force.resultant.y)


def test_refuses_a_vehicle_that_is_not_a_follower_and_a_missing_formation(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain.domain_id)
    try:
        with pytest.raises(ValueError, match='f9 is not a follower of formation wedge3'):
            FollowerNode(context=context, namespace='f9', parameter_overrides=[
                Parameter('formation_file', value=WEDGE3)])
        with pytest.raises(ValueError, match='formation_file is required'):
            FollowerNode(context=context, namespace='f1')
        with pytest.raises(ValueError, match='nowhere.yaml: cannot read'):
            FollowerNode(context=context, namespace='f1', parameter_overrides=[
                Parameter('formation_file', value='/nowhere.yaml')])
    finally:
        rclpy.try_shutdown(context=context)
