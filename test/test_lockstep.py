"""
Lockstep simulation: the step barrier, and real lockstep runs started by scripts/cfc-run.

A lockstep run over DDS, in each of the three process layouts (one process per node, per
robot, all in one), must record exactly the messages of the direct engine's reference run
(conftest.py: an obstacle and a formation change included), decoded and compared stamp for
stamp; so any two lockstep runs agree with each other too.
"""

import json
import math
import os
import subprocess

from cfc_analysis.analysis import read_run
from cfc_bringup.container import read_spec
from cfc_bringup.recorder import clock_stamp, is_hidden
from cfc_core.obstacles import body_clearance, Obstacle, RepulsionParameters
from cfc_core.parameters import VehicleParameters
from cfc_core.step_barrier import StepBarrier
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from conftest import REFERENCE_SECONDS  # noqa: I100 (the tests' own modules)
from test_direct import assert_identical, decoded, recorded, TF_MESSAGE_HASH
from test_system import assert_clean_logs, RUN

STEP = 10_000_000  # 10 ms [ns]


# -- the barrier ---------------------------------------------------------------------------

def test_the_barrier_advances_only_once_every_participant_acknowledged():
    barrier = StepBarrier(['/a', '/b'], STEP)
    assert barrier.now_ns == 0 and barrier.missing() == ['/a', '/b']
    assert barrier.acknowledge('/a', 0)
    assert not barrier.complete() and barrier.missing() == ['/b']
    with pytest.raises(RuntimeError, match='/b'):
        barrier.advance()
    assert barrier.acknowledge('/b', 0) and barrier.complete()
    assert barrier.advance() == STEP and barrier.missing() == ['/a', '/b']


def test_repeats_old_steps_and_strangers_are_ignored():
    barrier = StepBarrier(['/a'], STEP)
    assert barrier.acknowledge('/a', 0)
    assert not barrier.acknowledge('/a', 0)  # a repeat
    barrier.advance()
    assert not barrier.acknowledge('/a', 0)  # the old step
    assert not barrier.acknowledge('/a', 2 * STEP)  # a step not announced yet
    assert not barrier.acknowledge('/stranger', STEP)
    assert barrier.missing() == ['/a']


def test_a_lagging_participant_holds_the_clock_at_most_max_lead_steps_ahead():
    barrier = StepBarrier(['/a'], STEP, lagging=['/recorder'], max_lead=3)
    barrier.acknowledge('/a', 0)
    assert barrier.lagging_behind() == ['/recorder']  # it has not recorded step 0
    barrier.acknowledge('/recorder', 0)
    steps = 0
    while True:
        barrier.acknowledge('/a', barrier.now_ns)
        if not barrier.complete():
            break
        barrier.advance()
        steps += 1
    assert steps == 3 and barrier.now_ns == 3 * STEP  # 3 steps ahead of the recorder
    barrier.acknowledge('/recorder', STEP)
    assert barrier.complete() and barrier.advance() == 4 * STEP


def test_step_instants_are_exact_integers_after_many_steps():
    barrier = StepBarrier(['/a'], STEP, start_ns=5)
    for _ in range(100_000):
        barrier.acknowledge('/a', barrier.now_ns)
        barrier.advance()
    assert barrier.now_ns == 5 + 100_000 * STEP


@pytest.mark.parametrize('arguments, message', [
    (([], STEP), 'at least one'), ((['/a', '/a'], STEP), 'distinct'),
    ((['/a'], 0), 'step'), ((['/a'], STEP, 0, ['/a']), 'lagging'),
    ((['/a'], STEP, 0, (), 0), 'max_lead')])
def test_bad_barriers_are_refused(arguments, message):
    with pytest.raises(ValueError, match=message):
        StepBarrier(*arguments)


def test_the_recorder_reads_the_clock_it_acknowledges_from_the_raw_bytes():
    message = Clock()
    message.clock.sec, message.clock.nanosec = 1234, 560_000_000
    stamp = clock_stamp(serialize_message(message))
    assert (stamp.sec, stamp.nanosec) == (1234, 560_000_000)


def test_hidden_topics_are_not_recorded():
    assert is_hidden('/_lockstep/ack') and is_hidden('/fibonacci/_action/status')
    assert not is_hidden('/clock') and not is_hidden('/f1/odom')


def test_a_container_spec_must_name_known_nodes(tmp_path):
    spec = tmp_path / 'nodes.json'
    spec.write_text(json.dumps([{'executable': 'vehicle_sim',
                                 'arguments': ['--ros-args', '-r', '__ns:=/f1']}]))
    assert read_spec(str(spec)) == [('/f1/vehicle_sim', 'vehicle_sim',
                                     ['--ros-args', '-r', '__ns:=/f1'])]
    spec.write_text(json.dumps([{'executable': 'rm'}]))
    with pytest.raises(ValueError, match='node 0: expected executable'):
        read_spec(str(spec))
    spec.write_text('[')
    with pytest.raises(ValueError, match='nodes.json'):
        read_spec(str(spec))


# -- real runs -----------------------------------------------------------------------------

STEPS = int(round(REFERENCE_SECONDS / 0.01)) + 1  # the steps at 0, 0.01, ..., 8 s
DIAGNOSTICS = int(REFERENCE_SECONDS * 10) + 1  # at 10 Hz from the first step
LAYOUTS = ('node', 'robot', 'single')


@pytest.fixture(scope='module')
def lockstep_runs(reference, tmp_path_factory):
    """Run the reference experiment in lockstep over DDS, in each process layout."""
    path, _ = reference
    runs = {}
    for layout in LAYOUTS:
        output = tmp_path_factory.mktemp(layout) / 'run'
        result = subprocess.run([*RUN, path, '--no-progress', '--clock', 'lockstep',
                                 '--layout', layout, '--output', str(output)],
                                capture_output=True, text=True, timeout=600)
        runs[layout] = (result, output)
    return runs


def finished(runs, layout):
    """Return the run folder of ``layout``; fail with its exit code and log if it failed."""
    result, run = runs[layout]
    assert result.returncode == 0, (f'{layout} layout: exit {result.returncode}\n'
                                    f'{result.stderr[-3000:]}')
    return run


_REFERENCE_BYTES = {}


def reference_bytes(reference):
    """Return the reference run's `recorded` payloads, read once for every comparison."""
    folder = reference[1]
    if folder not in _REFERENCE_BYTES:
        _REFERENCE_BYTES[folder] = recorded(folder)
    return _REFERENCE_BYTES[folder]


def clock_stamps(run):
    """Return the stamps [ns] of every /clock message in the run's bag, in order."""
    with open(run / 'bag' / 'bag_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        return [message.clock.sec * 10**9 + message.clock.nanosec
                for _, _, _, message in reader.iter_decoded_messages(topics=['/clock'])]


@pytest.mark.system
def test_the_reference_run_has_every_step_its_obstacle_and_its_change(reference):
    _, run = reference
    messages = recorded(run)
    messages.update(decoded(run, topics=['/obstacles', '/f1/formation_force',
                                         '/f2/formation_force', '/formation/markers',
                                         '/leader/vehicle_state', '/f1/vehicle_state',
                                         '/f2/vehicle_state']))
    for name in ('leader', 'f1', 'f2'):
        assert len(messages[f'/{name}/odom'][3]) == STEPS
        assert len(messages[f'/{name}/command'][3]) == STEPS
        assert len(messages[f'/{name}/vehicle_state'][3]) == DIAGNOSTICS
    assert len(messages['/formation/energy'][3]) == STEPS
    for topic in ('/f1/formation_force', '/f2/formation_force', '/formation/markers',
                  '/leader/progress'):
        assert len(messages[topic][3]) == DIAGNOSTICS, topic
    # Every vehicle's map -> <v>/base_link on /tf at 50 Hz from the first step, with the
    # type hash of a real ROS 2 Jazzy installation's tf2_msgs/msg/TFMessage.
    assert len(messages['/tf'][3]) == 3 * (int(REFERENCE_SECONDS * 50) + 1)
    assert messages['/tf'][2] == TF_MESSAGE_HASH
    # The obstacles at the start, and the sets with and without the one on the leader's
    # path, stamped from when each is in force (handed out before the clock started).
    obstacles = messages['/obstacles'][3]
    assert [stamp for stamp, _ in obstacles] == [0, 3_000_000_000, 5_500_000_000]
    assert [text.count('Obstacle(') for _, text in obstacles] == [1, 2, 1]
    assert 'radius=0.5' in obstacles[1][1] and 'radius=0.5' not in obstacles[2][1]
    # The leader yields to the one on its path: its straight-line profile only speeds it
    # up until about 7.7 s, but it slows while the disc is there, keeping the margin.
    data = read_run(str(run / 'bag'))
    leader = data.poses['leader']
    t, x = leader[:, 0], leader[:, 1]
    # Its progress says so (the disc is obstacle 1 of its set), and that it was paced
    # (by its followers' lag: the start's, f2's stall) for a while.
    progress = data.progress
    yielding = progress[progress[:, 6] >= 0.0]
    assert set(yielding[:, 6]) == {1.0} and 3.0 <= yielding[0, 0] and yielding[-1, 0] < 5.5
    assert 0.5 < np.sum(progress[:, 5]) * 0.1 < REFERENCE_SECONDS - 0.5
    speed = np.gradient(x, t)
    there = (t >= 3.0) & (t <= 5.5)
    assert np.max(speed[there]) > speed[np.searchsorted(t, 5.5)] + 0.2
    disc = Obstacle(8.0, 0.0, 0.5)
    assert min(body_clearance(px, py, yaw, VehicleParameters(), disc)[0]
               for px, py, yaw in leader[there, 1:4]) >= 0.5
    assert len(messages['/formation/transition'][3]) == 1
    # The repulsion acts on f1 (an ObstacleForce entry in its forces, at 10 Hz) at exactly
    # the instants its clearance from the disc at (5, 5), less the lookahead times its
    # closing speed (from its recorded pose and speed), is within the sensing range;
    # never on f2, on the far side. The markers draw the obstacle once a second, with
    # the path.
    law, disc = RepulsionParameters(), Obstacle(5.0, 5.0, 1.0)
    pose, speed = data.poses['f1'], data.speeds['f1']

    def anticipated(stamp):
        k = int(np.argmin(np.abs(pose[:, 0] - stamp * 1e-9)))
        d, (nx, ny) = body_clearance(*pose[k, 1:4], VehicleParameters(), disc)
        closing = -speed[k, 1] * (math.cos(pose[k, 3]) * nx + math.sin(pose[k, 3]) * ny)
        return law.anticipated(d, closing)

    forces = messages['/f1/formation_force'][3]
    repelled = [stamp for stamp, text in forces if 'ObstacleForce(' in text]
    assert repelled and repelled == [stamp for stamp, _ in forces
                                     if anticipated(stamp) < law.sensing_range]
    assert not any('ObstacleForce(' in text for _, text in messages['/f2/formation_force'][3])
    # f2 stalls from 2 s to 3 s: its commands of those instants are not applied, so its
    # last applied one (of 1.99 s) times out after 0.2 s: every state from 2.20 s to
    # 3.00 s brakes, and from 3.01 s its commands apply again. Its vehicle state (10 Hz)
    # says so at exactly 2.2, 2.3, ..., 3.0 s; the others' only at 0 s, where every
    # vehicle's initial state has no command yet.
    timed_out = {name: [stamp for stamp, text in messages[f'/{name}/vehicle_state'][3]
                        if 'command_timed_out=True' in text] for name in ('leader', 'f1', 'f2')}
    assert timed_out == {'leader': [0], 'f1': [0],
                         'f2': [0] + [2_200_000_000 + k * 100_000_000 for k in range(9)]}
    drawn = [stamp for stamp, text in messages['/formation/markers'][3]
             if 'ns=obstacles,' in text]
    assert drawn == [k * 1_000_000_000 for k in range(int(REFERENCE_SECONDS) + 1)]
    assert clock_stamps(run) == [k * 10_000_000 for k in range(STEPS)]
    record = json.loads((run / 'run.json').read_text())
    assert (record['engine'], record['status']) == ('direct', 'time limit')
    assert record['simulated_time'] == pytest.approx(REFERENCE_SECONDS)


@pytest.mark.system
@pytest.mark.timeout(900)
def test_a_lockstep_run_ends_at_its_time_limit_with_every_step_recorded(lockstep_runs):
    run = finished(lockstep_runs, 'node')
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'time limit' and record['stall'] == {}
    assert record['simulated_time'] == pytest.approx(REFERENCE_SECONDS)
    assert 'lockstep_clock' in record['nodes']
    # A step that waited over resend_period (start-up on a loaded machine) is sent again:
    # every instant once, in order, and at most repeated.
    stamps = clock_stamps(run)
    assert sorted(set(stamps)) == [k * 10_000_000 for k in range(STEPS)]
    assert stamps == sorted(stamps)
    counts = json.loads((run / 'metrics.json').read_text())['messages_per_topic']
    assert not any(topic.startswith('/_') for topic in counts)
    print(f'lockstep, 3 robots, one process per node: {record["wall_time"]:.1f} s wall '
          f'for {REFERENCE_SECONDS:g} s simulated, start-up included')


@pytest.mark.system
@pytest.mark.timeout(900)
@pytest.mark.parametrize('layout', LAYOUTS)
def test_every_process_layout_records_the_reference_message_for_message(
        lockstep_runs, reference, layout):
    run = finished(lockstep_runs, layout)
    processes = set(json.loads((run / 'run.json').read_text())['nodes'])
    if layout == 'robot':
        assert {'leader', 'f1', 'f2', 'formation_monitor'} <= processes
    elif layout == 'single':
        assert 'nodes' in processes
    assert_identical(run, reference_bytes(reference))


@pytest.mark.system
@pytest.mark.timeout(900)
@pytest.mark.parametrize('layout', LAYOUTS)
def test_a_lockstep_run_leaves_no_error_in_any_log(lockstep_runs, layout):
    assert_clean_logs(finished(lockstep_runs, layout))


def test_in_lockstep_only_the_vehicle_receives_clock_and_only_the_monitor_acknowledges(
        ros_domain):
    from cfc_common.lockstep import ACK_TOPIC
    from cfc_follower.follower_node import FollowerNode
    from cfc_leader.leader_node import LeaderNode
    from cfc_monitor.monitor_node import MonitorNode
    from cfc_vehicle_sim.vehicle_node import VehicleSimNode
    from helpers.ros_harness import Harness
    from rclpy.parameter import Parameter

    config = os.path.join(os.path.dirname(RUN[0]), '..', 'config')
    formation = Parameter('formation_file',
                          value=os.path.join(config, 'formations', 'wedge3.yaml'))
    lockstep = Parameter('lockstep', value=True)
    h = Harness(ros_domain)
    try:
        h.add(VehicleSimNode(context=h.context, namespace='f1', parameter_overrides=[lockstep]))
        h.add(FollowerNode(context=h.context, namespace='f1',
                           parameter_overrides=[lockstep, formation]))
        h.add(LeaderNode(context=h.context, namespace='leader', parameter_overrides=[
            lockstep, Parameter('waypoint_file', value=os.path.join(
                config, 'trajectories', 'straight.yaml'))]))
        h.add(MonitorNode(context=h.context, parameter_overrides=[lockstep, formation]))

        def names(infos):
            return sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)

        h.spin_for(0.3)
        clock = names(h.probe.get_subscriptions_info_by_topic('/clock'))
        ack = names(h.probe.get_publishers_info_by_topic(ACK_TOPIC))
        assert clock == ['/f1/vehicle_sim'] and ack == ['/formation_monitor']
    finally:
        h.close()


# -- the scaling benchmark's measures (scripts/benchmark-scaling) ---------------------------

def test_late_steps_count_those_published_over_a_step_late_or_merged():
    from benchmarks.scaling import late_fraction
    stamps = [0, STEP, 2 * STEP, 4 * STEP]  # step 3 merged into the tick of step 4
    published = [s + 1_000_000 for s in stamps]
    published[1] += STEP  # 11 ms late
    late, rate = late_fraction(stamps, published)
    assert late == pytest.approx(2 / 5) and rate == pytest.approx(4 / 5)
    assert late_fraction(stamps, stamps) == (pytest.approx(1 / 5), pytest.approx(4 / 5))


def test_cpu_share_and_stamps_from_raw_messages():
    from benchmarks.scaling import cpu_percent, header_stamp
    from geometry_msgs.msg import PoseStamped
    assert cpu_percent([[0, 0.0], [5, 1.0], [15, 4.0]]) == pytest.approx(30.0)
    message = PoseStamped()
    message.header.stamp.sec, message.header.stamp.nanosec = 7, 30_000_000
    assert header_stamp(serialize_message(message)) == 7_030_000_000


# -- a command whose publisher the graph does not name yet ----------------------------------

def test_a_command_from_a_publisher_not_named_yet_is_held_then_obeyed(ros_domain):
    """
    Discovery tells a publisher before its node's name; the vehicle holds its command.

    Refusing it (as an intruder's) stalled lockstep runs on a busy machine at their first
    step: the step waits for exactly that command, which its follower sends once.
    """
    from types import SimpleNamespace

    from cfc_common.qos import data_qos
    from cfc_common.topics import UNKNOWN_NAME
    from cfc_msgs.msg import VehicleCommand
    from cfc_vehicle_sim.vehicle_node import VehicleSimNode
    from helpers.ros_harness import Harness
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    h = Harness(ros_domain)
    try:
        vehicle = h.add(VehicleSimNode(context=h.context, namespace='f1', parameter_overrides=[
            Parameter('lockstep', value=True), Parameter('controller', value='/f1/follower')]))
        graph = {'names': [(UNKNOWN_NAME, '_NODE_NAMESPACE_UNKNOWN_')]}
        vehicle.count_publishers = lambda topic: len(graph['names'])
        vehicle.get_publishers_info_by_topic = lambda topic: [
            SimpleNamespace(node_name=name, node_namespace=namespace)
            for name, namespace in graph['names']]
        odometry = h.collect(Odometry, '/f1/odom')
        h.set_clock(0)
        h.spin_until(lambda: len(odometry) == 1, timeout=30.0)  # the first step, at rest
        command = VehicleCommand(throttle_force=40.0, steering_angle=0.1)
        command.header.stamp = h.stamp()  # the command answering the state of 0 s
        commands = h.probe.create_publisher(VehicleCommand, '/f1/command', data_qos(True))
        h.set_clock(10_000_000)
        h.spin_until(lambda: commands.get_subscription_count() == 1, timeout=30.0)
        commands.publish(command)
        h.spin_until(lambda: vehicle.held is not None, timeout=30.0)
        h.spin_for(0.2)  # four retries while the name is unknown: still held
        assert vehicle.held is not None and vehicle.rejected_commands == 0
        assert len(odometry) == 1 and vehicle.core.command_ns is None
        assert vehicle._lockstep_wait().startswith('the graph to name the publisher')
        graph['names'] = [('follower', '/f1')]  # the graph learns the name: obeyed
        h.spin_until(lambda: len(odometry) == 2, timeout=30.0)
        assert vehicle.held is None and vehicle.rejected_commands == 0
        assert vehicle.core.command == (40.0, 0.1) and vehicle.core.command_ns == 0
        stamp = odometry[1].header.stamp
        assert (stamp.sec, stamp.nanosec) == (0, 10_000_000)
        assert vehicle._lockstep_wait() == ''
        # A named intruder beside it: the next command is refused and counted, not held.
        graph['names'] = [('follower', '/f1'), ('rogue', '/')]
        vehicle.publishers_seen = None
        command.header.stamp.nanosec = 10_000_000
        commands.publish(command)
        h.spin_until(lambda: vehicle.rejected_commands == 1, timeout=30.0)
        assert vehicle.held is None and vehicle.intruders == ('/rogue',)
    finally:
        h.close()


def test_a_waiting_clock_and_vehicle_say_on_diagnostics_what_they_wait_for(ros_domain):
    """What a stalled run's run.json quotes (`Run._on_diagnostics`): who lacks what."""
    from cfc_bringup.lockstep_clock import LockstepClock
    from cfc_bringup.runner import Run
    from diagnostic_msgs.msg import DiagnosticArray
    from helpers.ros_harness import Harness
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    h = Harness(ros_domain)
    try:
        h.add(LockstepClock(context=h.context, parameter_overrides=[
            Parameter('participants', value=['/formation_monitor']),
            Parameter('resend_period', value=0.05)]))
        reports = h.collect(DiagnosticArray, '/diagnostics')
        start = h.probe.create_client(Trigger, '/lockstep_clock/start')
        h.spin_until(start.service_is_ready, timeout=30.0)
        future = start.call_async(Trigger.Request())
        h.spin_until(future.done, timeout=30.0)
        run = Run.__new__(Run)  # only its diagnostics bookkeeping
        run.stall = {}

        def waits():
            for message in reports:
                run._on_diagnostics(message)
            reports.clear()
            return run.stall

        h.spin_until(lambda: waits().get('/lockstep_clock') == '/formation_monitor',
                     timeout=30.0)
    finally:
        h.close()
