"""
Live parameters: one range definition for start-up, descriptors and sets at run time.

The gains' dataclasses check their fields against the ranges of their metadata
(`cfc_core.parameters.check_ranges`): an experiment file is refused with them before a
run starts (test_reliability's table), the nodes' descriptors carry them, and a set at
run time through the parameter services (``scripts/cfc-param``) is checked by them again.
A running follower takes a new gain from its next step; the change is logged and is in
the bag on /parameter_events; a refused one changes nothing.
"""

from dataclasses import replace
import json
import os
import subprocess
import time

from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore
from cfc_core.formation import load_formation
from cfc_core.parameters import VehicleParameters
from cfc_core.speed_control import SpeedLoopGains
import pytest
from rosbags.highlevel import AnyReader
from test_system import CONFIG, experiment_file, RUN, stop_run

PARAM = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                     'scripts', 'cfc-param')


@pytest.mark.parametrize('build, message', [
    (lambda: ControllerGains(force_gain=500.0), 'force_gain must be in [0, 100], not 500.0'),
    (lambda: ControllerGains(heading_gain=float('nan')), 'heading_gain must be finite'),
    (lambda: SpeedLoopGains(integral_gain=2e6), 'integral_gain must be in [0, 1e+06]')])
def test_a_gain_outside_its_range_is_refused_with_the_reason(build, message):
    with pytest.raises(ValueError) as error:
        build()
    assert message in str(error.value)


def follower(gains):
    formation = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
    core = FollowerCore(formation, 'f1', VehicleParameters(), gains, SpeedLoopGains())
    places = formation.world_positions(0.0, 0.0, 0.0)
    for name, (x, y) in places.items():
        # f1 half a metre out of its place: a spring force to answer
        core.take_state(name, 0, x + (0.5 if name == 'f1' else 0.0), y, 0.0, 0.0)
    return core


def test_a_gain_set_while_running_takes_effect_at_the_next_step():
    default = ControllerGains()
    changed, fresh, unchanged = (follower(default),
                                 follower(replace(default, force_gain=2.0)),
                                 follower(default))
    changed.set_controller_gains(replace(default, force_gain=2.0))
    new, start, old = (core.update(0).desired_speed for core in (changed, fresh, unchanged))
    assert new == start  # as if it had been the start-up value
    assert new != old


def parameter_events(bag):
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/parameter_events']
        return [reader.deserialize(raw, c.msgtype)
                for c, _, raw in reader.messages(connections=wanted)]


@pytest.mark.timeout(200)
def test_gains_are_set_live_refused_with_the_reason_and_recorded(tmp_path):
    path = experiment_file(tmp_path, time_limit=40)
    run = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE, text=True)
    try:
        first = run.stderr.readline()  # "<name>: 3 vehicles on ROS domain N, ..."
        domain = first.split('ROS domain ')[1].split(',')[0]
        deadline = time.monotonic() + 60
        while 'starting the leader' not in run.stderr.readline():
            assert time.monotonic() < deadline and run.poll() is None

        def param(*args):
            return subprocess.run([PARAM, '--domain-id', domain, *args], capture_output=True,
                                  text=True, timeout=60)

        done = param('set', '/f1/follower', 'controller.force_gain', '2')
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip() == 'controller.force_gain: 0.7 -> 2.0'
        for value, reason in (('500', 'out of range'), ('nan', 'out of range'),
                              ('fast', 'Wrong parameter type')):
            done = param('set', '/f1/follower', 'controller.force_gain', value)
            assert done.returncode == 1 and reason in done.stderr, done.stderr
            assert len(done.stderr.strip().splitlines()) == 1
        assert param('get', '/f1/follower', 'controller.force_gain').stdout.strip() == \
            'controller.force_gain: 2.0'
        listed = param('list', '/f1/follower').stdout
        assert 'speed_loop.integral_gain: 20.0' in listed
        assert 'controller.force_gain: 2.0' in listed
        missing = param('get', '/f1/follower', 'controller.nosuch')
        assert missing.returncode == 2 and "no parameter 'controller.nosuch'" in missing.stderr
        run.stderr.read()
        assert run.wait(timeout=120) == 0
    finally:
        stop_run(run)
    log = (tmp_path / 'run' / 'logs' / 'f1.follower.log').read_text()
    assert 'controller.force_gain: 0.7 -> 2.0 (from the next step)' in log
    changes = [(event.node, p.name, p.value.double_value)
               for event in parameter_events(tmp_path / 'run' / 'bag')
               for p in event.changed_parameters]
    assert changes == [('/f1/follower', 'controller.force_gain', 2.0)]  # the refused: none
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert record['status'] == 'time limit'


def test_cfc_param_without_a_node_or_a_value_is_one_line_and_exit_2(ros_domain):
    for args, message in ((['get', '/nobody/here', 'x'], 'no such node on this domain'),
                          (['set', '/f1/follower', 'controller.force_gain'], 'set needs a value'),
                          (['get', 'f1/follower', 'x'], 'fully qualified node name')):
        done = subprocess.run([PARAM, '--domain-id', str(ros_domain.domain_id), *args],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def edge_springs(bag, a, b):
    """Return [(stamp [ns], k seen)] of edge a-b: its energy over half its squared error."""
    seen = []
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/formation/energy']
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            for edge in message.edges:
                if (edge.vehicle_a, edge.vehicle_b) == (a, b) \
                        and abs(edge.free_length_error) > 1e-3:
                    stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
                    seen.append((stamp, 2.0 * edge.potential_energy
                                 / edge.free_length_error ** 2))
    return seen


@pytest.mark.timeout(200)
def test_a_spring_constant_raised_mid_run_shows_in_the_energy(tmp_path):
    path = experiment_file(tmp_path, time_limit=45)
    run = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE, text=True)
    try:
        domain = run.stderr.readline().split('ROS domain ')[1].split(',')[0]
        deadline = time.monotonic() + 60
        while 'starting the leader' not in run.stderr.readline():
            assert time.monotonic() < deadline and run.poll() is None
        time.sleep(4.0)

        def param(*args):
            return subprocess.run([PARAM, '--domain-id', domain, *args], capture_output=True,
                                  text=True, timeout=60)

        refused = param('set', '/*', 'formation.f1-leader.k', '1e6')
        assert refused.returncode == 1, refused
        refusals = refused.stderr.strip().splitlines()
        assert len(refusals) == 3 and all('out of range' in line for line in refusals), refused
        done = param('set', '/*', 'formation.f1-leader.k', '5')
        assert done.returncode == 0, done.stderr
        holders = sorted(line.split(':')[0] for line in done.stdout.splitlines())
        assert holders == ['/f1/follower', '/f2/follower', '/formation_monitor']
        assert all(line.endswith('1.0 -> 5.0') for line in done.stdout.splitlines())
        # The leader's cruise speed: refused beyond what the vehicle can hold, else its
        # speed profile is rebuilt from the next step.
        fast = param('set', '/leader/leader', 'speed_profile.cruise_speed', '4.0')
        assert fast.returncode == 1 and 'terminal speed' in fast.stderr, fast.stderr
        slow = param('set', '/leader/leader', 'speed_profile.cruise_speed', '2.0')
        assert slow.returncode == 0, slow.stderr
        run.stderr.read()
        assert run.wait(timeout=120) == 0
    finally:
        stop_run(run)
    bag = tmp_path / 'run' / 'bag'
    events = {event.node: event.stamp.sec * 10**9 + event.stamp.nanosec
              for event in parameter_events(bag)
              for p in event.changed_parameters if p.name == 'formation.f1-leader.k'}
    assert set(events) == {'/f1/follower', '/f2/follower', '/formation_monitor'}
    changed = events['/formation_monitor']
    springs = edge_springs(bag, 'f1', 'leader')
    before = [k for stamp, k in springs if stamp < changed - 50_000_000]
    after = [k for stamp, k in springs if stamp > changed + 50_000_000]
    assert before and after
    # The monitor's energy of the edge is k (DL - |L|)^2 / 2 with the k of its instant.
    assert all(k == pytest.approx(1.0, rel=1e-9) for k in before)
    assert all(k == pytest.approx(5.0, rel=1e-9) for k in after)
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/leader/odom']
        speeds = [reader.deserialize(raw, c.msgtype).twist.twist.linear.x
                  for c, _, raw in reader.messages(connections=wanted)]
    assert max(speeds) > 2.2  # it had reached the first cruise speed, 2.5 m/s
    # ... and holds the new one, 2.0 m/s, until the run stops it (the last seconds brake)
    window = speeds[-600:-300]
    assert 1.9 < sum(window) / len(window) < 2.1
