"""The whole multi-process system, started by scripts/cfc-run exactly as a user starts it."""

import json
import math
import os
import re
import signal
import subprocess
import sys

from cfc_analysis.analysis import read_run
from cfc_analysis.settling import SHAPE_TOLERANCE
from cfc_bag.bag import read_summary
from cfc_bringup.experiment import load_experiment
from cfc_bringup.run_main import main
from helpers.cli import call_main
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
import yaml

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(TOP, 'config')
RUN = [os.path.join(TOP, 'scripts', 'cfc-run')]


def experiment_file(tmp_path, name='wedge3_straight', **settings):
    values = {'formation': os.path.join(CONFIG, 'formations', 'wedge3.yaml'),
              'trajectory': os.path.join(CONFIG, 'trajectories', 'straight.yaml'),
              'vehicle': os.path.join(CONFIG, 'vehicle.yaml'),
              'damping': True, 'cruise_speed': 2.5, 'time_limit': 60,
              'output': str(tmp_path / 'run')}
    values.update(settings)
    folder = tmp_path / 'config' / 'experiments'
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f'{name}.yaml'
    path.write_text(''.join(f'{key}: {json.dumps(value)}\n' for key, value in values.items()))
    return str(path)


def start_and_wait_for_the_leader(path):
    """Start cfc-run; return its process once it has started the leader."""
    process = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE,
                               text=True)
    for line in process.stderr:
        if 'starting the leader' in line:
            break
    return process


# What a node's log must never hold after a run that ended normally or by Ctrl-C.
ALARMS = re.compile(r'\[(FATAL|ERROR)\]|Traceback')


def assert_clean_logs(run):
    """No node logged FATAL, ERROR or a traceback (issue 23: clean shutdown)."""
    logs = sorted((run / 'logs').glob('*.log'))
    assert len(logs) >= 3, logs
    alarms = [f'{log.name}: {line}' for log in logs for line in log.read_text().splitlines()
              if ALARMS.search(line)]
    assert not alarms, '\n'.join(alarms[:10])


def stop_run(process):
    """Stop a cfc-run we started as a user would (Ctrl-C stops its nodes too), else kill it."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def assert_diagnostics(bag, duration):
    """
    Every node reported its health on /diagnostics once a second (REP-107), all the run.

    ``duration`` [s] is how long the run drove; each node reports from its start to its
    stop, which the orchestrator gives in order (the leader first, the recorder last).
    """
    reports, times = {}, {}
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/diagnostics']
        assert wanted and wanted[0].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
        for connection, received, raw in reader.messages(connections=wanted):
            for status in reader.deserialize(raw, connection.msgtype).status:
                reports.setdefault(status.name, []).append(status)
                times.setdefault(status.name, []).append(received * 1e-9)
    nodes = {'/leader/vehicle_sim', '/f1/vehicle_sim', '/f2/vehicle_sim', '/f1/follower',
             '/f2/follower', '/leader/leader', '/formation_monitor', '/cfc_recorder'}
    assert set(reports) == nodes
    for name, statuses in reports.items():
        # Through the run (a node's first report may come late on a busy machine: seen
        # 3 s beside stress-ng), at 1 Hz of wall time (its timer slips under load).
        span = times[name][-1] - times[name][0]
        assert span >= duration - 5.0, (name, span)
        assert len(statuses) >= 0.9 * span, (name, len(statuses), span)
        assert statuses[0].hardware_id == name.split('/')[1] if name.count('/') == 2 \
            else statuses[0].hardware_id == ''
        keys = {value.key for value in statuses[-1].values}
        assert {'step rate [Hz]', 'last input age [s]'} <= keys, name
        assert all(s.level in (0, 1, 2) and s.message for s in statuses)


# [s] The wedge settles at 22 s, in lockstep as in real time (beside stress-ng too): 10 s
# of the cruise after that.
STRAIGHT_SECONDS = 32.0


@pytest.fixture(scope='module')
def straight_run(tmp_path_factory):
    """One recorded run of the 3-robot wedge on the straight line, shared."""
    tmp_path = tmp_path_factory.mktemp('straight')
    path = experiment_file(tmp_path, time_limit=STRAIGHT_SECONDS)
    result = subprocess.run([*RUN, path, '--no-progress'], capture_output=True, text=True,
                            timeout=280)
    return result, tmp_path / 'run'


@pytest.mark.system
@pytest.mark.timeout(300)
def test_three_robot_wedge_straight_line_recorded_run(straight_run):
    result, run = straight_run
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'time limit' and record['failures'] == []
    assert all(not alive(node['pid']) for node in record['nodes'].values())
    metrics = json.loads((run / 'metrics.json').read_text())
    print(f'multi-process wedge3 straight: settled at {metrics["settling_time"]} s, '
          f'free-length error RMS over the cruise '
          f'{metrics["free_length_error_rms_cruise"]:.4f} m, min separation '
          f'{metrics["min_separation"]:.2f} m, PE peak {metrics["potential_energy_peak"]:.3f} J')
    # The same experiment settles within 1 % of its 5 m lengths in lockstep, at 22 s, its
    # closest pair 4.4 m apart (test_direct: the law, exactly). In real time, on a machine
    # busy with other work (or this suite's other worker), late inputs cost some of that:
    # here the formation must hold, with five times the margin.
    assert 0.0 < metrics['settling_time'] <= STRAIGHT_SECONDS - 4.0
    assert metrics['free_length_error_rms_cruise'] <= 5 * SHAPE_TOLERANCE * 5.0
    assert metrics['min_separation'] >= 2.5
    # The time limit runs from the leader's start; the recorded motion from its first
    # step under way, which a loaded machine delays (seen: 0.84 s), to the nodes' stop.
    assert metrics['duration'] >= STRAIGHT_SECONDS - 2.0
    counts = read_summary(str(run / 'bag'))
    assert counts == {topic: count for topic, count in metrics['messages_per_topic'].items()
                      if topic in counts}
    assert_stepping_laws(run / 'bag', ('leader', 'f1', 'f2'), ('f1', 'f2'),
                         metrics['duration'])
    # The leader starts once the recorder has matched every publisher: the bag holds each
    # vehicle's states from before it moved, the first at rest at its initial pose.
    experiment = load_experiment(str(run.parent / 'config' / 'experiments'
                                     / 'wedge3_straight.yaml'))
    poses = read_run(str(run / 'bag')).poses  # in map, through the bag's /tf_static
    for name, (x, y, yaw) in experiment.initial_poses().items():
        first = first_message(run / 'bag', f'/{name}/odom')
        pose, twist = first.pose.pose, first.twist.twist
        # REP-105: at the origin of its odom frame, whose origin in map is its start
        assert first.header.frame_id == f'{name}/odom'
        assert (pose.position.x, pose.position.y, pose.orientation.z) == (0.0, 0.0, 0.0)
        assert tuple(poses[name][0, 1:]) == pytest.approx((x, y, yaw), abs=1e-9), name
        assert (twist.linear.x, twist.angular.z) == (0.0, 0.0), name
    # ... and the leader drives off only once every vehicle has published its first state
    # (a vehicle holds it until its readers match: on a busy machine 1.3 s after the
    # leader's start was seen, with its follower held at rest meanwhile).
    moving = next(stamp for stamp, speed in odometry_speeds(run / 'bag', '/leader/odom')
                  if speed > 0.0)
    for name in experiment.formation.vehicles:
        assert stamps_of(run / 'bag', f'/{name}/odom')[0] < moving, name
    assert_diagnostics(run / 'bag', record['simulated_time'])
    # The monitor answers leader states, each at its stamp: all of them on a quiet machine;
    # beside stress-ng it missed 3 % (a state late to it is passed over), not the 90 % a
    # monitor at the diagnostics' 10 Hz would. The other diagnostics at about 10 Hz.
    leader = stamps_of(run / 'bag', '/leader/odom')
    energies = [e for e in stamps_of(run / 'bag', '/formation/energy') if e >= leader[0]]
    assert set(energies) <= set(leader)
    assert len(energies) >= 0.9 * len([s for s in leader if energies[0] <= s <= energies[-1]])
    for topic in ('/f1/formation_force', '/f2/formation_force', '/leader/progress',
                  '/formation/markers'):
        assert counts[topic] >= 0.5 * (leader[-1] - leader[0]) * 1e-9 * 10, topic
    assert counts['/leader/path'] == 1  # latched, recorded although published first
    for figure in ('positions', 'potential_energy', 'free_length_errors'):
        assert (run / 'figures' / f'{figure}.png').stat().st_size > 10_000
    assert sorted(os.listdir(run / 'logs')) == sorted(
        f'{name}.log' for name in record['nodes'])
    assert_clean_logs(run)
    # Each stopping node's subscribers had acknowledged all it sent: its writers asked
    # every 0.2 s (the run's Fast DDS profile; with the default 3 s most waited out 2 s).
    assert f'Fast DDS profile {os.path.join(CONFIG, "fastdds.xml")}' in result.stderr
    assert not [log.name for log in (run / 'logs').glob('*.log')
                if 'no acknowledgement within' in log.read_text()]
    with AnyReader([run / 'bag']) as reader:  # a standard reader opens the bag
        assert {c.msgtype for c in reader.connections} >= {
            'cfc_msgs/msg/FormationEnergy', 'cfc_msgs/msg/VehicleCommand',
            'nav_msgs/msg/Odometry', 'visualization_msgs/msg/MarkerArray'}


def first_message(bag, topic):
    """Return the first decoded message of ``topic`` in the bag (by log time)."""
    with open(next(bag.glob('*.mcap')), 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, _, _, message in reader.iter_decoded_messages(topics=[topic]):
            return message
    raise AssertionError(f'no {topic} in {bag}')


def odometry_speeds(bag, topic):
    """Return [(header stamp [ns], forward speed [m/s])] of an odometry topic."""
    with open(next(bag.glob('*.mcap')), 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        return [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.twist.twist.linear.x)
                for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]


def stamps_of(bag, topic):
    """Return the header stamps [ns] of one topic's messages, in the bag's order."""
    with open(next(bag.glob('*.mcap')), 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        return [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]


def assert_stepping_laws(bag, vehicles, followers, duration, step=10_000_000,
                         period=100_000_000):
    """
    Check what a real-time run guarantees whatever the machine's load.

    A vehicle integrates whole 10 ms steps: its states are on its 10 ms grid, in order,
    and span the run. (Everything is compared from the vehicle's first recorded state:
    the recorder may match its odometry a moment after the other nodes did.) Its vehicle
    state (a diagnostic) goes out with a state, at least one diagnostics period after
    the last. A follower answers states of its own: each command carries the stamp of
    one, in order, never two for one. (How many it answers is timing: its queue of 10
    drops states on a busy machine, by design, as it steers from the latest;
    scripts/benchmark-soak measures what arrives.)
    """
    for name in vehicles:
        states = stamps_of(bag, f'/{name}/odom')
        # They span the run (its duration [s] from the bag): no vehicle stopped stepping.
        assert (states[-1] - states[0]) * 1e-9 >= duration - 1.0, name
        assert all(b > a and (b - a) % step == 0 for a, b in zip(states, states[1:])), name
        diagnostics = [d for d in stamps_of(bag, f'/{name}/vehicle_state') if d >= states[0]]
        assert set(diagnostics) <= set(states), name
        gaps = np.diff(diagnostics)
        assert gaps.min() >= period - 1000, name
        # Each is the first state at least a period after the last: a period and a tick.
        assert len(diagnostics) >= 0.5 * (states[-1] - states[0]) / period, name
        if name in followers:
            # From the first state recorded: the recorder may match a vehicle's
            # odometry a moment after its follower did.
            commands = [c for c in stamps_of(bag, f'/{name}/command') if c >= states[0]]
            assert set(commands) <= set(states), name
            assert all(b > a for a, b in zip(commands, commands[1:])), name


@pytest.mark.parametrize('arguments, message', [
    (['missing.yaml'], 'missing.yaml: cannot read'),
    (['--domain-id', '250'], '--domain-id 250 is out of range'),
    (['--time-limit', '-1'], '--time-limit must be a finite number > 0, not -1.0'),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, monkeypatch, arguments,
                                                         message):
    monkeypatch.chdir(tmp_path)
    if arguments[0] != 'missing.yaml':
        arguments = [experiment_file(tmp_path), *arguments]
    code, _, err = call_main(main, 'cfc-run', *arguments)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / 'run').exists()


@pytest.mark.system
def test_the_wrapper_refuses_bad_input_in_one_line_with_exit_2(tmp_path):
    """scripts/cfc-run itself (the other refusals call its main in process)."""
    result = subprocess.run([*RUN, str(tmp_path / 'missing.yaml')], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr == f'cfc-run: {tmp_path / "missing.yaml"}: cannot read: No such file ' \
                            'or directory\n'
    assert result.stdout == '' and not (tmp_path / 'run').exists()


def test_bad_formation_in_an_experiment_names_the_file(tmp_path):
    broken = tmp_path / 'broken.yaml'
    broken.write_text(open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')).read()
                      .replace('k: 1.0', 'k: -1.0', 1))
    code, _, err = call_main(main, 'cfc-run', experiment_file(tmp_path, formation=str(broken)))
    assert code == 2
    assert err.strip() == (f'cfc-run: {broken}: edges[1].k must be a finite number in '
                           '[0, 10000], not -1.0')
    assert not (tmp_path / 'run').exists()


@pytest.mark.parametrize('engine', ['direct', 'ros'])
def test_a_vehicle_value_outside_its_range_is_refused_by_both_engines(tmp_path, engine):
    # mass 2e5 kg: beyond the [1e-3, 1e5] its node parameter declares, which the node
    # would refuse at start-up; refused before anything is written instead.
    vehicle = tmp_path / 'heavy.yaml'
    vehicle.write_text(open(os.path.join(CONFIG, 'vehicle.yaml')).read()
                       .replace('mass: 75.0', 'mass: 200000.0', 1))
    code, _, err = call_main(main, 'cfc-run', experiment_file(tmp_path, vehicle=str(vehicle)),
                             '--engine', engine)
    assert (code, err) == (2, f'cfc-run: {vehicle}: mass must be a finite number in '
                              f'[0.001, 100000], not 200000.0\n')
    assert not (tmp_path / 'run').exists()


def test_an_existing_run_is_refused_unless_overwrite(tmp_path):
    (tmp_path / 'run').mkdir()
    (tmp_path / 'run' / 'run.json').write_text('{}')
    path = experiment_file(tmp_path, time_limit=1)
    code, _, err = call_main(main, 'cfc-run', path)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert 'already holds a run (use --overwrite' in err
    assert (tmp_path / 'run' / 'run.json').read_text() == '{}'


@pytest.mark.system
def test_every_message_decodes_with_the_definitions_in_the_bag(straight_run):
    _, run = straight_run
    with AnyReader([run / 'bag'], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        count = sum(1 for c, _, raw in reader.messages()
                    if reader.deserialize(raw, c.msgtype) is not None)
    with open(next((run / 'bag').glob('*.mcap')), 'rb') as handle:
        decoded = sum(1 for _ in make_reader(
            handle, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert count == decoded == sum(read_summary(str(run / 'bag')).values())


@pytest.mark.system
def test_recorder_completeness_from_publication_sequence_numbers(straight_run):
    _, run = straight_run
    info = yaml.safe_load((run / 'bag' / 'metadata.yaml').read_text())
    completeness = json.loads(
        info['rosbag2_bagfile_information']['custom_data']['cfc_recorder_completeness'])
    # Each published at 100 Hz over the run (less 20 %: on a busy machine a vehicle's
    # timer slips, and a controller or the monitor answers each state it gets).
    seconds = json.loads((run / 'run.json').read_text())['simulated_time']
    for topic in ('/leader/odom', '/f1/odom', '/f2/odom', '/f1/command', '/formation/energy'):
        assert completeness[topic]['sent'] >= 0.8 * 100 * seconds, topic
    worst = min(value['completeness'] for value in completeness.values())
    print(f'recorder completeness: worst topic {100 * worst:.3f} % over '
          f'{len(completeness)} topics')
    assert worst >= 0.999


@pytest.mark.system
def test_recorded_energy_agrees_with_the_recorded_poses(straight_run):
    _, run = straight_run
    data = read_run(str(run / 'bag'))
    # Eq. 4-42 written out from the formation file itself, not by cfc_core (whose
    # formation_energy the monitor runs): the linear springs' k (|p_a - p_b| - DL)^2 / 2,
    # DL from the desired positions.
    with open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')) as handle:
        spec = yaml.safe_load(handle)
    desired = spec['positions']
    springs = [(edge['vehicles'][0], edge['vehicles'][1], edge['k'],
                math.dist(desired[edge['vehicles'][0]], desired[edge['vehicles'][1]]))
               for edge in spec['edges']]
    differences = []
    # In real time the recorder may match a publisher a moment after the monitor did:
    # compare where every vehicle's poses are in the bag (interpolation, not clamping),
    # and not in the monitor's first half second (its first energies extrapolate tracks
    # that hold a single pose, with no velocity yet).
    recorded = (max([s[0, 0] for s in data.poses.values()] + [data.energy_t[0] + 0.5]),
                min(s[-1, 0] for s in data.poses.values()))
    for k in range(0, len(data.energy_t), 25):
        t = data.energy_t[k]
        if not recorded[0] <= t <= recorded[1]:
            continue
        positions = {n: (np.interp(t, s[:, 0], s[:, 1]), np.interp(t, s[:, 0], s[:, 2]))
                     for n, s in data.poses.items()}
        recomputed = sum(0.5 * k * (math.dist(positions[a], positions[b]) - length) ** 2
                         for a, b, k, length in springs)
        differences.append(abs(recomputed - data.potential_energy[k]))
    print(f'energy recomputed from poses: max difference {max(differences):.2e} J, '
          f'peak {np.max(data.potential_energy):.3f} J')
    # In real time the monitor takes each state as it comes, moved along its velocity to
    # the instant: on a machine busy with other work a state comes late and the estimate
    # differs from the recorded pose (0.5 % of the peak at most beside stress-ng and
    # another run, but 19 % at one instant of another run beside stress-ng); a wrong law
    # or constant is off by its whole size at every instant. Nine in ten within 2 %.
    assert np.percentile(differences, 90) <= 2e-2 * max(1.0, np.max(data.potential_energy))


@pytest.mark.system
def test_replay_is_received_with_the_original_types(straight_run, ros_domain):
    _, run = straight_run
    received = []
    process = subprocess.Popen(
        [sys.executable, '-c', RECEIVER], env=ros_domain.env(), stdout=subprocess.PIPE,
        text=True)
    try:
        assert process.stdout.readline().strip() == 'READY'
        result = subprocess.run(
            [os.path.join(TOP, 'scripts', 'cfc-bag'), 'replay', str(run / 'bag'),
             '--start', '20', '--duration', '8', '--topics', '/f1/formation_force',
             '/leader/odom'], env=ros_domain.env(), capture_output=True, text=True,
            timeout=120)
        assert result.returncode == 0, result.stderr
        received = json.loads(process.stdout.readline())
    finally:
        process.kill()
        process.wait()
    info = yaml.safe_load((run / 'bag' / 'metadata.yaml').read_text())
    first = info['rosbag2_bagfile_information']['starting_time']['nanoseconds_since_epoch']
    window = (first + 20_000_000_000, first + 28_000_000_000)
    with open(next((run / 'bag').glob('*.mcap')), 'rb') as handle:
        expected = {'/f1/formation_force': 0, '/leader/odom': 0}
        for _, channel, message in make_reader(handle).iter_messages(topics=list(expected)):
            if window[0] <= message.log_time < window[1]:
                expected[channel.topic] += 1
    print(f'replay of 8 s: received {received["FormationForce"]} of '
          f'{expected["/f1/formation_force"]} forces, {received["Odometry"]} of '
          f'{expected["/leader/odom"]} states')
    # A real-time run on a busy machine merges some steps; the window must still hold
    # enough states for the 99 % below to mean something (800 at full rate).
    assert expected['/leader/odom'] > 400 and expected['/f1/formation_force'] > 40
    assert received['FormationForce'] >= 0.99 * expected['/f1/formation_force']
    assert received['Odometry'] >= 0.99 * expected['/leader/odom']
    assert received['edges'] == 2  # f1's edges to the leader and to f2, as recorded


RECEIVER = """
import json, sys, time
import rclpy
from cfc_msgs.msg import FormationForce
from nav_msgs.msg import Odometry
rclpy.init()
node = rclpy.create_node('replay_receiver')
got = {'FormationForce': 0, 'Odometry': 0, 'edges': 0}
def force(message):
    got['FormationForce'] += 1
    got['edges'] = len(message.edges)
def state(message):
    got['Odometry'] += 1
node.create_subscription(FormationForce, '/f1/formation_force', force, 1000)
node.create_subscription(Odometry, '/leader/odom', state, 1000)
print('READY', flush=True)
last, start = None, time.monotonic()
while time.monotonic() - start < 100:
    rclpy.spin_once(node, timeout_sec=0.1)
    total = got['FormationForce'] + got['Odometry']
    if total and total == last and time.monotonic() - changed > 2.0:
        break
    if total != last:
        last, changed = total, time.monotonic()
print(json.dumps(got), flush=True)
"""
