"""
The direct engine: the cores in one process give the very messages the ROS graph gives.

The same experiment runs in lockstep over DDS (one process per node, started by
``scripts/cfc-run``) and on the direct engine (``cfc-run --engine direct``); every decoded
message of every data topic (what the nodes publish: ``/rosout``, ``/parameter_events``
and ``/clock`` aside) must be identical, stamp for stamp, and so must each topic's type,
offered QoS and type hash in the bag.
"""

import json
import os
import signal
import subprocess
import sys
import time

from cfc_analysis.analysis import read_run
from cfc_analysis.settling import SHAPE_TOLERANCE
from cfc_bringup.run_main import main
from helpers.cli import call_main
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from test_system import CONFIG, experiment_file, RUN
import yaml

# /diagnostics: each node's health, paced by the wall clock (cfc_common.status)
NOT_COMPARED = {'/rosout', '/parameter_events', '/clock', '/diagnostics'}
# ROS 2 Jazzy's type hash of tf2_msgs/msg/TFMessage (geometry2), as a real installation has it.
TF_MESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


def _stamp(message):
    if hasattr(message, 'markers'):
        header = message.markers[0].header
    elif hasattr(message, 'transforms'):
        header = message.transforms[0].header
    else:
        header = message.header
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def _profiles(metadata):
    """
    Return a topic's offered QoS profiles, each once.

    A topic with several publishers (/tf: one per vehicle, all alike) lists those the
    recorder had discovered when it subscribed, which depends on discovery's timing.
    """
    return sorted({json.dumps(profile, sort_keys=True)
                   for profile in yaml.safe_load(metadata)})


def recorded(run):
    """
    Return {topic: (type, offered QoS, type hash, sorted CDR payloads)} of a run's bag.

    Both engines serialise with the same CDR (`cfc_common.cdr`, checked byte for byte
    against rclpy's serializer in test_cdr), so two runs recorded the same messages
    exactly when their payloads are the same bytes, but for the zeros that pad a payload
    sent over DDS to a multiple of 4 bytes (the next message's alignment): both are
    padded so here.
    """
    return _read(run, lambda schema, channel, message: message.data
                 + bytes(-len(message.data) % 4))


def decoded(run, topics=None):
    """Return {topic: (type, offered QoS, type hash, [(stamp, repr of message), ...])}."""
    decoder = DecoderFactory()
    decoders = {}

    def decode(schema, channel, message):
        if channel.id not in decoders:
            decoders[channel.id] = decoder.decoder_for(channel.message_encoding, schema)
        value = decoders[channel.id](message.data)
        return _stamp(value), repr(value)

    return _read(run, decode, topics)


def _read(run, payload, topics=None):
    """Return {topic: (type, offered QoS, type hash, sorted [payload(...), ...])}."""
    topics_found, channels = {}, {}
    with open(os.path.join(run, 'bag', 'bag_0.mcap'), 'rb') as handle:
        for schema, channel, message in make_reader(handle).iter_messages(
                log_time_order=False):
            if channel.topic in NOT_COMPARED or topics is not None and \
                    channel.topic not in topics:
                continue
            entry = channels.get(channel.id)
            if entry is None:  # the QoS's YAML parsed once per channel, not per message
                entry = channels[channel.id] = topics_found.setdefault(channel.topic, (
                    schema.name, _profiles(channel.metadata['offered_qos_profiles']),
                    channel.metadata['topic_type_hash'], []))
            entry[3].append(payload(schema, channel, message))
    for entry in topics_found.values():
        entry[3].sort()
    return topics_found


def run(path, *args, timeout=600):
    """Run ``scripts/cfc-run`` as a user does; on the direct engine, its main in process."""
    if '--engine' in args and args[args.index('--engine') + 1] == 'direct':
        code, _, err = call_main(main, 'cfc-run', path, '--no-progress', *args)
        assert code == 0, err[-3000:]
        return
    result = subprocess.run([*RUN, path, '--no-progress', *args], capture_output=True,
                            text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]


def assert_identical(ros, direct):
    """Both runs' bags hold the same topics, types, QoS and messages (`recorded` folders)."""
    ros, direct = recorded(ros), recorded(direct) if not isinstance(direct, dict) else direct
    assert sorted(direct) == sorted(ros)
    for topic, (type_name, qos, type_hash, messages) in ros.items():
        other = direct[topic]
        assert other[:3] == (type_name, qos, type_hash), topic
        assert len(other[3]) == len(messages), topic
        different = sum(a != b for a, b in zip(messages, other[3]))
        assert not different, f'{topic}: {different} of {len(messages)} messages differ'


@pytest.mark.system
@pytest.mark.timeout(900)
def test_five_robots_on_the_racetrack_identical_over_dds_and_direct(tmp_path):
    """
    The larger case: 5 robots, 4 followers of 2 or 3 neighbours, for 12 s (1201 steps).

    The 3-robot reference (conftest.py, 8 s) is compared in test_lockstep. The leader is
    still on the main straight at 12 s (its first corner is at 64 m, about 27 s): what is
    compared is the lockstep's order, exactly, with twice the vehicles.
    """
    seconds = 12.0
    path = experiment_file(
        tmp_path, formation=os.path.join(CONFIG, 'formations', 'wedge5.yaml'),
        trajectory=os.path.join(CONFIG, 'trajectories', 'racetrack.yaml'),
        time_limit=seconds, output=str(tmp_path / 'ros'))
    run(path, '--clock', 'lockstep')
    run(path, '--engine', 'direct', '--output', str(tmp_path / 'direct'))
    ros = recorded(tmp_path / 'ros')
    steps = int(round(seconds / 0.01)) + 1
    # One state message per vehicle per step; the diagnostics at 10 Hz from the first.
    diagnostics = int(seconds * 10) + 1
    for name in ('leader', 'f1', 'f2', 'f3', 'f4'):
        assert len(ros[f'/{name}/odom'][3]) == steps
        assert len(ros[f'/{name}/vehicle_state'][3]) == diagnostics
    assert len(ros['/formation/markers'][3]) == diagnostics
    assert len(ros['/leader/progress'][3]) == diagnostics
    assert not any(topic.endswith('/pose') for topic in ros)
    assert len(ros['/tf'][3]) == 5 * (int(seconds * 50) + 1)
    assert ros['/tf'][2] == TF_MESSAGE_HASH
    assert_identical(tmp_path / 'ros', tmp_path / 'direct')
    record = json.loads((tmp_path / 'direct' / 'run.json').read_text())
    assert (record['engine'], record['status']) == ('direct', 'time limit')
    assert record['simulated_time'] == pytest.approx(seconds)
    metrics = json.loads((tmp_path / 'direct' / 'metrics.json').read_text())
    assert metrics['messages_per_topic']['/clock'] == steps
    assert os.path.isdir(tmp_path / 'direct' / 'figures')
    print(f'wedge5 racetrack {seconds:g} s: direct engine {record["wall_time"]:.1f} s '
          f'wall ({record["speed"]:g}x real time)')


PROBE = """
import os, sys
from cfc_bringup.direct import DirectRun
from cfc_bringup.experiment import load_experiment
from cfc_bringup.run_folder import prepare_output

def participants():
    with open('/proc/self/maps') as handle:
        return sum('/dev/shm/fastrtps' in line for line in handle)

experiment = load_experiment(sys.argv[1])
prepare_output(sys.argv[2], False)
code = DirectRun(experiment, sys.argv[2], log=lambda text: None).execute()
print('direct', code, participants())
if sys.argv[3] == 'control':
    import rclpy
    rclpy.init()
    node = rclpy.create_node('probe')
    print('control', participants())
"""


def test_the_direct_engine_creates_no_dds_participant(tmp_path, ros_domain):
    path = experiment_file(tmp_path, time_limit=1.0)
    env = ros_domain.env()
    result = subprocess.run([os.path.join(os.path.dirname(sys.executable), 'python'), '-c',
                             PROBE, path, str(tmp_path / 'run'), 'control'],
                            capture_output=True, text=True, timeout=120, env=env)
    lines = dict(line.split(' ', 1) for line in result.stdout.splitlines()
                 if line.startswith(('direct', 'control')))
    assert lines['direct'] == '0 0', result.stderr[-2000:]
    # The probe is able to see one: a participant maps Fast DDS's shared memory.
    assert int(lines['control']) > 0


@pytest.mark.system
def test_sigint_leaves_a_readable_bag_and_exit_130(tmp_path):
    path = experiment_file(tmp_path, time_limit=300.0,
                           trajectory=os.path.join(CONFIG, 'trajectories', 'racetrack.yaml'))
    process = subprocess.Popen([*RUN, path, '--engine', 'direct', '--no-progress'],
                               stderr=subprocess.PIPE, text=True)
    for line in process.stderr:
        if 'on the direct engine' in line:
            break
    # Interrupted once it has flushed messages to the bag (not at a fixed wall time).
    bag = tmp_path / 'run' / 'bag' / 'bag_0.mcap'
    deadline = time.monotonic() + 120
    while not (bag.exists() and bag.stat().st_size > 100_000):
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=120)
    assert process.returncode == 130
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert record['status'] == 'interrupted'
    data = read_run(tmp_path / 'run' / 'bag')
    assert len(data.poses['leader']) > 10
    assert os.path.exists(tmp_path / 'run' / 'bag' / 'metadata.yaml')


@pytest.mark.parametrize('settings, arguments, message', [
    ({}, ['--engine', 'bogus'], "invalid choice: 'bogus'"),
    ({'engine': 'direct', 'layout': 'single'}, [], 'layout: the direct engine'),
    ({'engine': 'direct', 'clock': 'realtime'}, [], 'clock: the direct engine'),
    ({}, ['--engine', 'direct', '--layout', 'robot'], '--layout: the direct engine'),
    ({}, ['--engine', 'direct', '--clock', 'realtime'], '--clock realtime'),
    ({'engine': 'warp'}, [], 'engine must be one of ros, direct'),
    ({'formation': '/nonexistent/wedge.yaml'}, ['--engine', 'direct'], 'cannot read'),
])
def test_bad_engine_settings_are_one_line_exit_2_and_write_nothing(
        tmp_path, settings, arguments, message):
    path = experiment_file(tmp_path, **settings)
    code, _, err = call_main(main, 'cfc-run', path, '--no-progress', *arguments)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('cfc-run: ') and message in lines[0], err
    assert not (tmp_path / 'run').exists()


@pytest.mark.system
def test_the_wedge_settles_on_the_straight_line(tmp_path):
    # The system test's experiment in lockstep order: the law alone, no machine timing.
    path = experiment_file(tmp_path, time_limit=45)
    run(path, '--engine', 'direct')
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    rms = metrics['free_length_error_rms_cruise']
    print(f'direct engine, wedge3 straight: settled at {metrics["settling_time"]:.2f} s, '
          f'free-length error RMS over the cruise {rms:.5f} m')
    # Settled (by the one rule) well before the time limit, and held within 1 % of the
    # 5 m lengths from then on.
    assert 0.0 < metrics['settling_time'] <= 30.0
    assert rms <= SHAPE_TOLERANCE * 5.0
    assert metrics['min_separation'] >= 4.0


@pytest.mark.system
def test_without_diagnostics_only_states_frames_commands_energy_and_clock_are_recorded(tmp_path):
    path = experiment_file(tmp_path, time_limit=5, diagnostics_rate=0, tf_rate=0)
    run(path, '--engine', 'direct')
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    counts = metrics['messages_per_topic']
    steps = 501
    assert {topic: count for topic, count in counts.items() if count} == {
        '/clock': steps, '/leader/path': 1, '/obstacles': 1, '/formation/energy': steps,
        # each vehicle's map -> odom, once: without it its odometry has no map pose
        '/tf_static': 3,
        **{f'/{name}/{kind}': steps for name in ('leader', 'f1', 'f2')
           for kind in ('odom', 'command')}}
    # The analysis still finds the leader (its progress topic, with no message) and
    # its start (its measured speed).
    assert metrics['leader'] == 'leader' and metrics['vehicles'] == ['leader', 'f1', 'f2']


@pytest.mark.system
def test_a_run_folder_stands_alone_once_its_files_are_edited_or_left_behind(tmp_path,
                                                                            reference):
    from cfc_analysis.analysis import run_formation
    from cfc_bringup.bag_main import main as bag_main
    from cfc_core.formation import load_formation
    import shutil

    formation = tmp_path / 'mine.yaml'
    formation.write_text(open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')).read())
    used = load_formation(str(formation))
    path = experiment_file(tmp_path, formation=str(formation), engine='direct', time_limit=3)
    code, _, err = call_main(main, 'cfc-run', path, '--no-progress')
    assert code == 0, err
    # The formation file edited, the run folder copied to "another machine" and the
    # source files gone: every later reading takes what the run used from the run folder.
    formation.write_text(formation.read_text().replace('k: 1.0', 'k: 7.0'))
    assert load_formation(str(formation)) != used
    copy = tmp_path / 'elsewhere' / 'run'
    shutil.copytree(tmp_path / 'run', copy)
    formation.unlink()
    shutil.rmtree(tmp_path / 'config')
    assert run_formation(str(copy / 'bag')) == used
    code, out, err = call_main(bag_main, 'cfc-bag', 'metrics', str(copy / 'bag'))
    assert code == 0, err
    recorded = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    recorded.pop('status')
    assert json.loads(out) == json.loads(json.dumps(recorded))
    # The reference run's change: the formation it changed to is in its record too.
    config = yaml.safe_load((reference[1] / 'config.yaml').read_text())
    (change,) = config['changes']
    assert change['formation_document']['name'] == 'vee3'
    assert config['trajectory_document'] == yaml.safe_load(
        open(os.path.join(CONFIG, 'trajectories', 'straight.yaml')))
