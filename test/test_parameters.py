"""
Live parameters: one range definition for start-up, descriptors and sets at run time.

The gains' dataclasses check their fields against the ranges of their metadata
(`cfc_core.parameters.check_ranges`): an experiment file is refused with them before a
run starts (test_reliability's table), the nodes' descriptors carry them, and a set at
run time through the parameter services (``scripts/cfc-param``) is checked by them again.
A running follower takes a new gain from its next step; the change is logged and is in
the bag on /parameter_events; a refused one changes nothing.
"""

import bisect
from dataclasses import replace
import json
import os
import signal
import subprocess
import time

from cfc_analysis.analysis import read_run, run_formation
from cfc_analysis.live_constants import edge_constants, edge_energy_record_error
from cfc_bag.bag import read_summary
from cfc_bringup.param_main import main as param_main
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore
from cfc_core.formation import load_formation
from cfc_core.parameters import VehicleParameters
from cfc_core.speed_control import SpeedLoopGains
from helpers.cli import call_main
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from test_system import alive, assert_clean_logs, CONFIG, experiment_file, RUN, stop_run

PARAM = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                     'scripts', 'cfc-param')


@pytest.mark.parametrize('build, message', [
    (lambda: ControllerGains(force_gain=500.0),
     'force_gain must be a finite number in [0, 100], not 500.0'),
    (lambda: ControllerGains(heading_gain=float('nan')),
     'heading_gain must be a finite number in [1e-06, 100], not nan'),
    (lambda: SpeedLoopGains(integral_gain=2e6),
     'integral_gain must be a finite number in [0, 1e+06], not 2000000.0')])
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


# A safety net only: the run is ended by Ctrl-C once every call is done and the cruise
# speed's window is in (a busy machine makes the calls slow; a time limit cut them off).
LIVE_SECONDS = 240.0
# A loaded machine's discovery can take many seconds: every call waits up to this long.
WAIT = '60'
# The leader's speed is judged from 3 s after the set, for 5 s, on its stamps; 1 s more.
# (On the direct engine it is within 0.05 m/s of the new speed 1 s after the set, within
# 0.015 m/s 2 s after.)
WINDOW_DELAY, WINDOW_LENGTH = 3.0, 5.0  # [s]
WINDOW_END = WINDOW_DELAY + WINDOW_LENGTH + 1.5  # [s] after the set
# A command the vehicle drives on is late once the state it answers is this old [s]:
# five steps where one is on time.
COMMAND_LATE = 0.05


def stamp_s(message):
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


@pytest.fixture(scope='module')
def live_run(tmp_path_factory):
    """
    One real-time run in which gains, a spring constant and the cruise speed are set live.

    ``scripts/cfc-param`` runs once as a user types it (the wrapper); every other call
    is its main in this process, with the same arguments. The run ends by Ctrl-C, as a
    user ends one, once the calls are done and ``WINDOW_END`` s have passed since the
    cruise speed was set.
    """
    tmp_path = tmp_path_factory.mktemp('live')
    # The vehicles' states at every step: a command timeout shows at the step it happens.
    # The robot layout (a process per robot, its nodes' parameters as in any layout):
    # less CPU than a process per node.
    # A 500 m road (200 s at cruise): the run ends by its Ctrl-C however long a busy
    # machine takes over the calls (beside stress-ng the leader once reached the end of
    # the 150 m one first).
    road = tmp_path / 'road.yaml'
    road.write_text('name: road\nframe_id: map\nwaypoints:\n  - [0.0, 0.0]\n'
                    '  - [500.0, 0.0]\n')
    path = experiment_file(tmp_path, time_limit=LIVE_SECONDS, diagnostics_rate=100,
                           layout='robot', trajectory=str(road))
    run = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE, text=True)
    calls = {}
    try:
        domain = run.stderr.readline().split('ROS domain ')[1].split(',')[0]
        deadline = time.monotonic() + 120
        while 'starting the leader' not in run.stderr.readline():
            assert time.monotonic() < deadline and run.poll() is None, 'the run did not start'
        started = time.monotonic()

        def param(*args):
            return call_main(param_main, 'cfc-param', '--domain-id', domain, '--wait', WAIT,
                             *args)

        calls['gain'] = param('set', '/f1/follower', 'controller.force_gain', '2')
        done = subprocess.run([PARAM, '--domain-id', domain, '--wait', WAIT, 'set', '/*',
                               'formation.f1-leader.k', '1e6'],
                              capture_output=True, text=True, timeout=120)
        calls['bad k'] = (done.returncode, done.stdout, done.stderr)
        # The edge named the other way round from its file's order: the same constant.
        calls['k'] = param('set', '/*', 'formation.leader-f1.k', '5')
        calls['bad gains'] = [param('set', '/f1/follower', 'controller.force_gain', value)
                              for value in ('500', 'nan', 'fast')]
        calls['get'] = param('get', '/f1/follower', 'controller.force_gain')
        calls['list'] = param('list', '/f1/follower')
        calls['no such'] = param('get', '/f1/follower', 'controller.nosuch')
        # The leader's cruise speed last (each call above takes a second or more: a new
        # participant's discovery), once it is close to the first (2.5 m/s; 2.4 m/s 8 s
        # after its start; the run is in real time): refused beyond what the vehicle can
        # hold, else its speed profile is rebuilt from the next step.
        time.sleep(max(0.0, started + 8.0 - time.monotonic()))
        calls['fast'] = param('set', '/leader/leader', 'speed_profile.cruise_speed', '4.0')
        calls['slow'] = param('set', '/leader/leader', 'speed_profile.cruise_speed', '2.0')
        set_at = time.monotonic()
        time.sleep(max(0.0, set_at + WINDOW_END - time.monotonic()))
        assert run.poll() is None, 'the run ended before its Ctrl-C'
        run.send_signal(signal.SIGINT)
        rest = run.stderr.read()
        code = run.wait(timeout=180)
    finally:
        stop_run(run)
    return code, rest, calls, tmp_path / 'run'


@pytest.mark.system
def test_the_live_run_ends_by_ctrl_c_with_its_bag(live_run):
    code, rest, _, run = live_run
    assert code == 130, rest[-3000:]
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'interrupted'
    # Each node ended on the Ctrl-C itself (no SIGTERM or SIGKILL needed), exit code 0.
    assert {node['stopped'] for node in record['nodes'].values()} == {'SIGINT (0)'}, record
    assert all(not alive(node['pid']) for node in record['nodes'].values())
    assert (run / 'bag' / 'metadata.yaml').is_file()
    # The bag holds the whole run, its tail included: the leader's state of the
    # monitor's last instant (each energy comes from the states of its instant, which
    # the recorder took before it) ...
    data = read_run(run / 'bag')
    assert data.poses[data.leader][-1, 0] >= data.energy_t[-1], record
    # ... and the leader's odometry at 100 Hz, less what a busy machine costs: a
    # vehicle's timer that fires late integrates the steps it missed and publishes once
    # (`VehicleCore.follow_clock`), so the rate is no law. Beside stress-ng with three
    # test workers it fell to 79 % once, beside another experiment over DDS to 74 %.
    odometry = read_summary(str(run / 'bag'))['/leader/odom']
    assert odometry >= 0.6 * 100 * record['simulated_time'], (odometry, record)
    assert_clean_logs(run)


@pytest.mark.system
@pytest.mark.timeout(300)
def test_gains_are_set_live_refused_with_the_reason_and_recorded(live_run):
    _, _, calls, run = live_run
    code, out, err = calls['gain']
    assert code == 0 and out.strip() == 'controller.force_gain: 0.7 -> 2.0', err
    for (code, _, err), reason in zip(calls['bad gains'], (
            'out of range', 'out of range', 'Wrong parameter type')):
        assert code == 1 and reason in err and len(err.strip().splitlines()) == 1, err
    assert calls['get'][1].strip() == 'controller.force_gain: 2.0'
    listed = calls['list'][1]
    assert 'speed_loop.integral_gain: 20.0' in listed
    assert 'controller.force_gain: 2.0' in listed
    code, _, err = calls['no such']
    assert code == 2 and "no parameter 'controller.nosuch'" in err
    log = (run / 'logs' / 'f1.log').read_text()  # the robot's process: its nodes' logs
    assert 'controller.force_gain: 0.7 -> 2.0 (from the next step)' in log
    changes = [(event.node, p.name, p.value.double_value)
               for event in parameter_events(run / 'bag')
               for p in event.changed_parameters if p.name.startswith('controller.')]
    assert changes == [('/f1/follower', 'controller.force_gain', 2.0)]  # the refused: none


def test_cfc_param_without_a_node_or_a_value_is_one_line_and_exit_2(ros_domain):
    for args, message in ((['--wait', '1', 'get', '/nobody/here', 'x'],
                           'its get_parameters service did not appear in 1 s'),
                          (['set', '/f1/follower', 'controller.force_gain'], 'set needs a value'),
                          (['get', 'f1/follower', 'x'], 'fully qualified node name'),
                          (['--wait', 'nan', 'get', '/f1/follower', 'x'], '--wait must be')):
        code, _, err = call_main(param_main, 'cfc-param', '--domain-id', ros_domain.domain_id,
                                 *args)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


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


@pytest.mark.system
@pytest.mark.timeout(300)
def test_a_spring_constant_raised_mid_run_shows_in_the_energy(live_run):
    _, _, calls, run = live_run
    code, _, err = calls['bad k']  # through scripts/cfc-param
    refusals = err.strip().splitlines()
    assert code == 1 and len(refusals) == 3, err
    assert all('out of range' in line for line in refusals), err
    code, out, err = calls['k']
    assert code == 0, err
    holders = sorted(line.split(':')[0] for line in out.splitlines())
    assert holders == ['/f1/follower', '/f2/follower', '/formation_monitor']
    assert all(line.endswith(': formation.f1-leader.k: 1.0 -> 5.0') for line in out.splitlines())
    bag = run / 'bag'
    events = {event.node: event.stamp.sec * 10**9 + event.stamp.nanosec
              for event in parameter_events(bag)
              for p in event.changed_parameters if p.name == 'formation.f1-leader.k'}
    assert set(events) == {'/f1/follower', '/f2/follower', '/formation_monitor'}
    changed = events['/formation_monitor']
    springs = sorted(edge_springs(bag, 'f1', 'leader'))
    # The monitor's energy of the edge is k (DL - |L|)^2 / 2 with the k it held when it
    # computed it: 1 up to the set, 5 from then on, switched once in the stamps' order.
    # An energy is stamped with its states' instant, which a busy machine's monitor
    # computes late: the switch is at the set's stamp at the latest, plus a step and the
    # half step by which stamps lead the monitor's clock (+5 ms seen on an idle machine),
    # and earlier by the monitor's lag (2 s allowed). In real time the states may lead the
    # monitor's clock by more, as long as its /clock comes late: +56 ms seen while one of
    # the two cores ran at half the other's speed; 0.5 s allowed (a set never applied, or
    # applied seconds late, still fails).
    assert all(k == pytest.approx(1.0, rel=1e-9) or k == pytest.approx(5.0, rel=1e-9)
               for _, k in springs), springs
    raised = [k > 3.0 for _, k in springs]
    switch = raised.index(True)
    assert 0 < switch and all(raised[switch:]), 'not one switch from 1 to 5'
    print(f'the energy switched to k = 5 at {(springs[switch][0] - changed) * 1e-9:+.3f} s '
          f'from the set')
    assert changed - 2_000_000_000 < springs[switch][0] < changed + 500_000_000
    # The analysis, from the run folder alone: the formation the run started with and the
    # sets recorded on /parameter_events, each from its instant on, give every recorded
    # edge energy as k e^2 / 2 (eq. 4-29); the start's constants alone do not.
    data, formation = read_run(str(bag)), run_formation(str(bag))
    sets = [(s.node, s.name, s.value) for s in data.constant_sets]
    assert sorted(sets) == [(node, 'formation.f1-leader.k', 5.0) for node in sorted(events)]
    assert edge_energy_record_error(data, formation) < 1e-9
    started = edge_constants(data, formation)[0]
    assert list(started) == [1.0] * len(data.edge_names)  # wedge3's file: every k is 1
    assert edge_energy_record_error(replace(data, constant_sets=[]),
                                    formation) > 0.5 * 4.0 * 1e-3 ** 2
    metrics = json.loads((run / 'metrics.json').read_text())
    assert metrics['constants_set_live'] == 1  # the monitor's own
    assert metrics['edge_energy_record_error'] < 1e-9


@pytest.mark.system
@pytest.mark.timeout(300)
def test_the_cruise_speed_set_live_is_held_from_then_on(live_run):
    _, _, calls, run = live_run
    code, _, err = calls['fast']
    assert code == 1 and 'terminal speed' in err, err
    assert calls['slow'][0] == 0, calls['slow'][2]
    bag = run / 'bag'
    set_at = [event.stamp.sec * 10**9 + event.stamp.nanosec
              for event in parameter_events(bag) for p in event.changed_parameters
              if p.name == 'speed_profile.cruise_speed']
    assert len(set_at) == 1
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/leader/odom']
        states = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                  reader.messages(connections=wanted)]
        wanted = [c for c in reader.connections if c.topic == '/leader/vehicle_state']
        vehicle = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                   reader.messages(connections=wanted)]
        wanted = [c for c in reader.connections if c.topic == '/leader/command']
        commands = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                    reader.messages(connections=wanted)]
    timed_out = [stamp_s(m) for m in vehicle if m.command_timed_out]
    # How old the command each vehicle state was under is: its stamp less that of the
    # state the command answered (each command is stamped with it; the throttle forces
    # vary from step to step, so the latest command of that force is the one). On time:
    # the answer to the state a step before, 10 ms.
    answered = {}  # throttle force -> stamps of the commands with it
    for command in commands:
        answered.setdefault(command.throttle_force, []).append(stamp_s(command))
    answered = {force: sorted(stamps) for force, stamps in answered.items()}
    ages = {}  # state's stamp -> age of its command [s]
    for state in vehicle:
        stamps_of = answered.get(state.commanded_throttle_force, ())
        before = bisect.bisect_right(stamps_of, stamp_s(state))
        if before:
            ages[stamp_s(state)] = stamp_s(state) - stamps_of[before - 1]
    # Every state after the first command was under one of the recorded commands.
    assert len(ages) >= len(vehicle) - 100, (len(ages), len(vehicle))
    held = [t for t, age in ages.items() if age > COMMAND_LATE]
    stamps = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in states])
    speeds = np.array([s.twist.twist.linear.x for s in states])
    assert speeds[stamps < set_at[0] * 1e-9].max() > 2.2  # it was near 2.5 m/s first
    # ... and holds 2.0 m/s from 3 s after the set for 5 s (a window on the stamps).
    start = set_at[0] * 1e-9 + WINDOW_DELAY
    window = (stamps > start) & (stamps < start + WINDOW_LENGTH)
    assert stamps[-1] > start + WINDOW_LENGTH + 1.0, \
        'the live sets took too long for the window to remain'
    assert speeds[window].mean() == pytest.approx(2.0, abs=0.05)
    # Within 0.1 m/s at every step, unless a busy machine held the leader's command past
    # the vehicle's command_timeout (0.2 s) in or shortly before the window (the vehicle
    # then brakes for safety, as it must, and the speed loop takes a few seconds to
    # recover), or held its commands back: the vehicle drove on an old one (seen beside
    # stress-ng: 0.18 m/s off with no timeout).
    braked = [t for t in timed_out if start - 4.0 < t < start + WINDOW_LENGTH]
    late = [t for t in held if start - 4.0 < t < start + WINDOW_LENGTH]
    deviation = np.abs(speeds[window] - 2.0).max()
    print(f'the leader within {deviation:.3f} m/s of 2.0 m/s; '
          f'{len(braked)} of its steps timed out a command and {len(late)} drove on one '
          f'over {COMMAND_LATE * 1e3:.0f} ms old, in or just before the window (the '
          f'median command {np.median(list(ages.values())) * 1e3:.0f} ms old)')
    assert deviation < 0.1 or braked or late
