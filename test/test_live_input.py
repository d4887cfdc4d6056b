"""
Bad live data cannot halt the formation (issue 23, item 5).

A message from the network with a non-finite or out-of-range field is dropped whole and
counted per topic (`cfc_common.conversions`), by the very rule the start-up check uses
(`cfc_core.obstacles.obstacle`, `cfc_core.formation_change.check_timing`); the node keeps
the last good value and says WARN on /diagnostics, naming the topic.

A mixed array (one good obstacle, one bad) is dropped whole: an obstacle list without
the bad entry could hide a real obstacle, so the last good list is the safer one.
"""

import math
import os

from cfc_bringup.domain import claim_domain
from cfc_common.conversions import change_of, checked_path, DroppedInputs, obstacles_of
from cfc_common.messages import obstacles_message
from cfc_common.qos import LATCHED_QOS
from cfc_common.status import OK, WARN
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore
from cfc_core.formation import load_formation
from cfc_core.obstacles import build_obstacles, Obstacle
from cfc_core.parameters import VehicleParameters
from cfc_follower.follower_node import FollowerNode
from cfc_monitor.monitor_node import MonitorNode
from cfc_msgs.msg import (FormationChange, FormationEnergy, FormationForce, ObstacleArray,
                          VehicleCommand)
from diagnostic_msgs.msg import DiagnosticArray
from helpers.ros_harness import Harness
from nav_msgs.msg import Odometry
import pytest
from rclpy.parameter import Parameter

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WEDGE3 = os.path.join(TOP, 'config', 'formations', 'wedge3.yaml')
NAN, INF = math.nan, math.inf
GOOD = Obstacle(6.5, 5.5, 0.5)  # 2 m beside f1's body in wedge3 led from (10, 0): it repels

# (x, y, radius) of each bad obstacle and the field its refusal names
BAD = {'NaN radius': ((6.5, 5.5, NAN), 'radius'),
       'NaN x': ((NAN, 5.5, 0.5), 'x'),
       'inf radius': ((6.5, 5.5, INF), 'radius'),
       'zero radius': ((6.5, 5.5, 0.0), 'radius'),
       'negative radius': ((6.5, 5.5, -1.0), 'radius'),
       'NaN y': ((6.5, NAN, 0.5), 'y'),
       'inf x': ((INF, 5.5, 0.5), 'x'),
       'far x': ((2e6, 5.5, 0.5), 'x'),
       'huge radius': ((6.5, 5.5, 1e308), 'radius')}


def array(*discs):
    """Return a cfc_msgs/ObstacleArray of (x, y, radius) discs, unchecked."""
    message = ObstacleArray()
    message.obstacles = obstacles_message([Obstacle(*disc) for disc in discs]).obstacles
    return message


# --- the rule, ROS-free ---------------------------------------------------------------

@pytest.mark.parametrize('case', sorted(BAD))
def test_one_rule_refuses_each_bad_obstacle_at_start_and_live(case):
    (x, y, radius), field = BAD[case]
    with pytest.raises(ValueError) as at_start:
        build_obstacles([{'x': x, 'y': y, 'radius': radius}], 'site.yaml')
    with pytest.raises(ValueError) as live:
        obstacles_of(array((x, y, radius)))
    start_text, live_text = str(at_start.value), str(live.value)
    assert start_text.startswith(f'site.yaml: obstacles[1].{field} must be ')
    assert live_text.startswith(f'/obstacles: obstacles[1].{field} must be ')
    # one rule: the same reason after the source
    assert start_text.split(': ', 1)[1] == live_text.split(': ', 1)[1]
    assert '\n' not in live_text


def test_good_obstacles_pass_live_as_at_start():
    assert obstacles_of(array((1.0, -2.0, 0.5), (0.0, 0.0, 1e6))) == (
        Obstacle(1.0, -2.0, 0.5), Obstacle(0.0, 0.0, 1e6))
    assert obstacles_of(array()) == ()


def test_a_mixed_array_is_dropped_whole_and_the_last_good_list_kept():
    core = FollowerCore(load_formation(WEDGE3), 'f1', VehicleParameters(),
                        ControllerGains(), obstacles=(GOOD,))
    dropped = DroppedInputs()
    for discs in [((1.0, 1.0, 0.5), (6.5, 5.5, NAN)), ((NAN, 0.0, 1.0), (2.0, 2.0, 1.0))]:
        taken = dropped.take('/obstacles', obstacles_of, array(*discs))
        assert taken is None  # nothing of it: not even the good entry
        if taken is not None:
            core.set_obstacles(taken)
    assert core.obstacles == (GOOD,)
    assert dropped.counts == {'/obstacles': 2}
    assert 'obstacles[1].x' in dropped.reasons['/obstacles']  # the latest reason
    with pytest.raises(ValueError, match=r'obstacles\[2\]\.radius'):
        obstacles_of(array((1.0, 1.0, 0.5), (6.5, 5.5, NAN)))


def test_dropped_inputs_name_every_topic_in_one_line():
    dropped = DroppedInputs()
    assert dropped.warning() is None and dropped.total == 0
    assert dropped.take('/a', lambda value: value * 2, 21) == 42
    dropped.drop('/obstacles', '/obstacles: obstacles[1].radius must be > 0, not 0.0')
    dropped.drop('/f2/odom', 'a non-finite or implausible state')
    dropped.drop('/f2/odom', 'a non-finite or implausible state')
    text = dropped.warning()
    assert '\n' not in text and '2 on /f2/odom' in text and '1 on /obstacles' in text
    assert dropped.values() == {'dropped messages': '/f2/odom: 2, /obstacles: 1'}
    assert dropped.total == 3


@pytest.mark.parametrize('transition', [NAN, INF, 0.0, -1.0])
def test_a_change_with_a_bad_transition_is_refused_by_the_schedules_rule(transition):
    with open(WEDGE3) as stream:
        message = FormationChange(formation='wedge3', document=stream.read(),
                                  transition_time=transition, sequence=1)
    message.header.stamp.sec = 5
    with pytest.raises(ValueError, match=r'^/formation/transition: transition must be'):
        change_of(message)
    message.transition_time = 2.0
    target, start, duration = change_of(message)
    assert (target.name, start, duration) == ('wedge3', 5.0, 2.0)
    message.document = 'positions: [1, 2'
    with pytest.raises(ValueError, match=r'^/formation/transition: not YAML'):
        change_of(message)


def test_a_path_with_a_bad_point_is_refused():
    assert checked_path([(0.0, 0.0), (5.0, 1.0)], '/leader/path') == [(0.0, 0.0), (5.0, 1.0)]
    for bad in (NAN, INF, 2e6):
        with pytest.raises(ValueError, match=r'^/leader/path: poses\[2\] '):
            checked_path([(0.0, 0.0), (bad, 1.0)], '/leader/path')


# --- the nodes, in process --------------------------------------------------------------

@pytest.fixture
def domain():
    """Claim a ROS domain for this test alone, from 60..79."""
    for domain_id in range(60, 80):
        try:
            claim = claim_domain(domain_id)
        except RuntimeError:
            continue
        yield claim
        claim.release()
        return
    raise RuntimeError('no free ROS domain id in 60..79')


class FormationHarness(Harness):
    """Follower f1 and the monitor of wedge3; the probe sends every vehicle's odometry."""

    def __init__(self, domain, obstacles_file):
        super().__init__(domain)
        common = [Parameter('use_sim_time', value=True),
                  Parameter('diagnostics_rate', value=100.0),
                  Parameter('formation_file', value=WEDGE3)]
        self.follower = self.add(FollowerNode(context=self.context, namespace='f1',
                                              parameter_overrides=common))
        # The monitor publishes GOOD, latched, at its start, as in a run.
        self.monitor = self.add(MonitorNode(context=self.context, parameter_overrides=[
            *common, Parameter('obstacles_file', value=obstacles_file)]))
        self.pubs = {name: self.probe.create_publisher(Odometry, f'/{name}/odom', 10)
                     for name in ('leader', 'f1', 'f2')}
        # another process's publisher on /obstacles, latched as the monitor's
        self.obstacles_pub = self.probe.create_publisher(ObstacleArray, '/obstacles',
                                                         LATCHED_QOS)
        self.commands = self.collect(VehicleCommand, '/f1/command')
        self.forces = self.collect(FormationForce, '/f1/formation_force')
        self.energies = self.collect(FormationEnergy, '/formation/energy')
        self.diagnostics = self.collect(DiagnosticArray, '/diagnostics')
        self.places = load_formation(WEDGE3).world_positions(10.0, 0.0, 0.0)
        self.spin_until(lambda: all(
            publisher.get_subscription_count() >= 2 - (name == 'f1')
            for name, publisher in self.pubs.items())
            and self.obstacles_pub.get_subscription_count() >= 2
            and self.follower.command_pub.get_subscription_count() > 0
            and self.follower.force_pub.get_subscription_count() > 0
            and self.monitor.energy_pub.get_subscription_count() > 0
            and all(node.status.publisher.get_subscription_count() > 0
                    for node in (self.follower, self.monitor)), 30.0)

    def step(self):
        """One 10 ms step, every vehicle in its place; return f1's command and the energy."""
        self.set_clock(self.now_ns + 10_000_000)
        commands, energies = len(self.commands), len(self.energies)
        with_energy = self.monitor.core.tracks['f1'].known  # the leader's state makes it
        for name in ('f2', 'leader'):
            self.pubs[name].publish(self.odometry(name, *self.places[name]))
        self.spin_until(lambda: all(  # f1's step answers its own state: neighbours first
            receipt == self.now_ns for receipt in self.follower.core.last_receipt.values()),
            30.0)
        self.pubs['f1'].publish(self.odometry('f1', *self.places['f1']))
        self.spin_until(lambda: len(self.commands) > commands
                        and self.monitor.core.tracks['f1'].stamp == self.now_ns * 1e-9
                        and (not with_energy or len(self.energies) > energies), 30.0)
        return self.commands[-1], self.energies[-1] if with_energy else None

    def status_of(self, node, wanted):
        """Return ``node``'s DiagnosticStatus once one on /diagnostics is ``wanted``."""
        name = node.get_fully_qualified_name()

        def found():
            return [status for array in self.diagnostics for status in array.status
                    if status.name == name and wanted(status)]
        node.status.report()  # now, not at its next second
        self.spin_until(found, 30.0)
        return found()[-1]


@pytest.fixture
def harness(domain, tmp_path):
    path = tmp_path / 'obstacles.yaml'
    path.write_text(f'obstacles: [{{x: {GOOD.x}, y: {GOOD.y}, radius: {GOOD.radius}}}]\n')
    h = FormationHarness(domain, str(path))
    yield h
    h.close()


def check_following(harness, obstacle_energy):
    """f1 follows (not braking), every published number finite, the good obstacle held."""
    forces = len(harness.forces)
    command, energy = harness.step()
    core, step = harness.follower.core, harness.follower.last_step
    assert not step.stale and not step.non_finite and step.forces is not None
    assert command.throttle_force > -core.vehicle.max_throttle_force  # not braking to rest
    assert math.isfinite(command.throttle_force) and math.isfinite(command.steering_angle)
    harness.spin_until(lambda: len(harness.forces) > forces, 30.0)
    force = harness.forces[-1]
    assert [entry.obstacle for entry in force.obstacles] == [0]  # GOOD, still held
    assert all(math.isfinite(entry.clearance) and entry.clearance > 0.0
               for entry in force.obstacles)
    assert math.isfinite(force.resultant.x) and math.isfinite(force.resultant.y)
    assert math.isfinite(energy.potential_energy) and math.isfinite(energy.obstacle_energy)
    assert energy.obstacle_energy == pytest.approx(obstacle_energy, rel=1e-12)


def test_bad_obstacles_from_another_process_do_not_halt_the_follower(harness):
    harness.spin_until(lambda: harness.follower.core.obstacle_schedule.newest == (GOOD,),
                       30.0)
    assert harness.monitor.core.obstacle_schedule.newest == (GOOD,)
    harness.step()
    harness.step()
    _, energy = harness.step()
    assert energy.obstacle_energy > 0.0  # GOOD is within f1's sensing range
    check_following(harness, energy.obstacle_energy)
    for node in (harness.follower, harness.monitor):
        harness.status_of(node, lambda status: status.level == OK)

    for count, case in enumerate(('NaN radius', 'NaN x', 'inf radius'), start=1):
        harness.obstacles_pub.publish(array(BAD[case][0]))
        harness.spin_until(lambda count=count: all(
            node.dropped.counts.get('/obstacles') == count
            for node in (harness.follower, harness.monitor)), 30.0)
        for _ in range(3):  # it stays the latest message: the follower goes on following
            check_following(harness, energy.obstacle_energy)

    for node in (harness.follower, harness.monitor):
        status = harness.status_of(node, lambda status: status.level == WARN)
        assert '3 on /obstacles' in status.message and '\n' not in status.message
        assert 'obstacles[1].radius' in status.message  # the last reason: inf radius
        values = {pair.key: pair.value for pair in status.values}
        assert values['dropped messages'] == '/obstacles: 3'
        assert node.core.obstacles == (GOOD,)
