"""
Lockstep simulation: the step barrier, and real lockstep runs started by scripts/cfc-run.

Two lockstep runs of the same experiment must record the same states, commands and
energies, and so must the three process layouts (one process per node, per robot, all in
one): the decoded messages are compared, stamp for stamp.
"""

import json
import os
import subprocess

from cfc_bringup.container import read_spec
from cfc_bringup.recorder import clock_stamp, is_hidden
from cfc_core.step_barrier import StepBarrier
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from test_system import experiment_file, RUN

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

COMPARED = ('odom', 'command', 'energy', 'formation_force')
SIMULATED = 8.0  # [s] per run
STEPS = int(round(SIMULATED / 0.01)) + 1  # the steps at 0, 0.01, ..., 8 s
DIAGNOSTICS = int(SIMULATED * 10) + 1  # at 10 Hz from the first step


def recorded(run):
    """Return {(topic, stamp ns): decoded fields} of the states, commands, energies, forces."""
    values = {}
    with open(run / 'bag' / 'bag_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages():
            if channel.topic.rsplit('/', 1)[-1] not in COMPARED:
                continue
            stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
            if channel.topic.endswith('odom'):
                p, q = message.pose.pose.position, message.pose.pose.orientation
                fields = (p.x, p.y, q.z, q.w, message.twist.twist.linear.x)
            elif channel.topic.endswith('command'):
                fields = (message.throttle_force, message.steering_angle)
            elif channel.topic.endswith('formation_force'):
                fields = (message.resultant.x, message.resultant.y,
                          *(e.damper.x for e in message.edges))
            else:
                fields = (message.potential_energy, message.torsional_energy,
                          *(e.length for e in message.edges))
            assert (channel.topic, stamp) not in values, 'one message per topic and step'
            values[(channel.topic, stamp)] = fields
    return values


@pytest.fixture(scope='module')
def lockstep_runs(tmp_path_factory):
    """Four 8 s lockstep runs of the 3-robot wedge: node layout twice, robot, single."""
    runs = {}
    for label, layout in (('node', 'node'), ('node again', 'node'), ('robot', 'robot'),
                          ('single', 'single')):
        tmp_path = tmp_path_factory.mktemp(layout)
        path = experiment_file(tmp_path, clock='lockstep', layout=layout,
                               time_limit=SIMULATED)
        result = subprocess.run([*RUN, path, '--no-progress'], capture_output=True,
                                text=True, timeout=240)
        runs[label] = (result, tmp_path / 'run')
    return runs


@pytest.mark.timeout(900)
def test_a_lockstep_run_ends_at_its_time_limit_with_every_step_recorded(lockstep_runs):
    result, run = lockstep_runs['node']
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'time limit'
    assert record['simulated_time'] == pytest.approx(SIMULATED)
    assert 'lockstep_clock' in record['nodes']
    metrics = json.loads((run / 'metrics.json').read_text())
    counts = metrics['messages_per_topic']
    # A step that waited over resend_period (start-up on a loaded machine) is sent again.
    assert counts['/clock'] >= STEPS
    for topic in ('/leader/odom', '/f1/odom', '/f2/command', '/formation/energy'):
        assert counts[topic] == STEPS, topic
    for topic in ('/f1/formation_force', '/f2/vehicle_state', '/leader/progress',
                  '/formation/markers'):
        assert counts[topic] == DIAGNOSTICS, topic
    assert not any(topic.startswith('/_') for topic in counts)
    print(f'lockstep, 3 robots, one process per node: {record["wall_time"]:.1f} s wall '
          f'for {SIMULATED:g} s simulated, start-up included')


@pytest.mark.timeout(900)
def test_two_lockstep_runs_record_identical_states_commands_and_energies(lockstep_runs):
    first, second = (recorded(lockstep_runs[label][1]) for label in ('node', 'node again'))
    # 3 states, 3 commands and the energy at every step; 2 followers' forces at 10 Hz
    assert len(first) == 7 * STEPS + 2 * DIAGNOSTICS
    assert first.keys() == second.keys()
    different = [key for key in first if first[key] != second[key]]
    assert not different, f'{len(different)} messages differ, first {different[:3]}'


@pytest.mark.timeout(900)
@pytest.mark.parametrize('layout', ['robot', 'single'])
def test_every_process_layout_gives_the_same_results_in_lockstep(lockstep_runs, layout):
    result, run = lockstep_runs[layout]
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((run / 'run.json').read_text())
    processes = set(record['nodes'])
    if layout == 'robot':
        assert {'leader', 'f1', 'f2', 'formation_monitor'} <= processes
    else:
        assert 'nodes' in processes
    reference = recorded(lockstep_runs['node'][1])
    values = recorded(run)
    assert values.keys() == reference.keys()
    different = [key for key in values if values[key] != reference[key]]
    assert not different, f'{len(different)} messages differ, first {different[:3]}'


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
    from cfc_bringup.bench_scaling import late_fraction
    stamps = [0, STEP, 2 * STEP, 4 * STEP]  # step 3 merged into the tick of step 4
    published = [s + 1_000_000 for s in stamps]
    published[1] += STEP  # 11 ms late
    late, rate = late_fraction(stamps, published)
    assert late == pytest.approx(2 / 5) and rate == pytest.approx(4 / 5)
    assert late_fraction(stamps, stamps) == (pytest.approx(1 / 5), pytest.approx(4 / 5))


def test_cpu_share_and_stamps_from_raw_messages():
    from cfc_bringup.bench_scaling import cpu_percent, header_stamp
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
