"""
Faults survived, bad input refused, nothing lost: against the real multi-process system.

Every run here is started by scripts/cfc-run, on a ROS domain of its own.
"""

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time

from cfc_analysis.analysis import read_run
from cfc_bag.bag import read_summary
from cfc_bringup.run_main import main as run_main
from helpers.cli import call_main
from helpers.run_probe import wait_for_odometry_span
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from test_system import (alive, CONFIG, experiment_file, RUN, start_and_wait_for_the_leader,
                         stop_run)
import yaml


def messages(bag, topic):
    """Return [(log_time, message)] of one topic, decoded with the bag's definitions."""
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [(t, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages(connections=connections)]


def stamp_ns(message):
    # Integer nanoseconds: seconds since 1970 as a float lose a quarter of a microsecond.
    return message.header.stamp.sec * 10**9 + message.header.stamp.nanosec


# A backstop above the sum of kill_after_start's own bounded waits (the probe's minute, the
# run's 90 s after the kill, stop_run's minute), so that a slow step fails with its message.
KILL_TIMEOUT = 300


def kill_after_start(tmp_path, node, delay=3.0, **settings):
    """
    Run the wedge on the straight line; SIGKILL ``node`` once the run is ``delay`` s old.

    ``node`` may be a list: each is killed, one right after the other. The run's age is
    read on the leader's stamps (a probe on the run's domain waits for ``delay`` s of
    them, up to 150 s: discovery is slow on a loaded machine, and the orchestrator itself
    waits up to 120 s for its graph). The diagnostics go out
    at every step, so the vehicle states show each step.
    """
    settings.setdefault('diagnostics_rate', 100)
    path = experiment_file(tmp_path, **settings)
    process = start_and_wait_for_the_leader(path)
    # The rest of the orchestrator's stderr, read as it comes (a full pipe would stall it)
    # and shown if a step below fails.
    said = []
    reader = threading.Thread(target=lambda: said.extend(process.stderr), daemon=True)
    reader.start()
    try:
        record = json.loads((tmp_path / 'run' / 'run.json').read_text())
        # (up to the orchestrator's own wait for its graph to be ready, and then some)
        wait_for_odometry_span(record['domain_id'], '/leader/odom', delay, timeout=150.0)
        record = json.loads((tmp_path / 'run' / 'run.json').read_text())
        killed_at = time.time()
        for name in [node] if isinstance(node, str) else node:
            os.kill(record['nodes'][name]['pid'], signal.SIGKILL)
        code = process.wait(timeout=90)
    except (TimeoutError, subprocess.TimeoutExpired) as error:
        raise AssertionError(f'{error}; cfc-run said:\n' + ''.join(said)[-4000:]) from error
    finally:
        stop_run(process)  # Ctrl-C first: a killed cfc-run would leave its nodes running
        reader.join(timeout=10)
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    return code, record, killed_at


@pytest.mark.system
@pytest.mark.timeout(KILL_TIMEOUT)
def test_sigkill_of_the_recorder_is_reported_and_the_bag_recovered(tmp_path):
    code, record, killed_at = kill_after_start(tmp_path, 'recorder')
    assert code == 1
    assert record['status'] == 'failed' and 'recorder exited with code -9' in record['message']
    assert record['bag_recovered'] is True
    bag = tmp_path / 'run' / 'bag'
    assert (bag / 'metadata.yaml').exists()
    states = messages(bag, '/leader/odom')
    lost = killed_at - states[-1][0] * 1e-9  # real-time run: log times are wall times
    print(f'recorder killed: the last {lost:.3f} s before the kill were lost '
          f'({len(states)} leader states kept)')
    assert 0.0 <= lost <= 0.5
    assert all(not alive(node['pid']) for node in record['nodes'].values())
    assert (tmp_path / 'run' / 'metrics.json').exists()  # analysed from the recovered bag


@pytest.mark.system
@pytest.mark.timeout(KILL_TIMEOUT)
def test_sigkill_of_the_controllers_brakes_their_vehicles_and_names_them(tmp_path):
    # A follower's controller and the leader's, killed together: each vehicle loses its
    # commands; the orchestrator names both (the second died while the others ran on).
    killed = {'f1.follower': 'f1', 'leader.leader': 'leader'}
    code, record, _ = kill_after_start(tmp_path, list(killed))
    assert code == 1 and record['status'] == 'failed', record
    assert any(record['message'].startswith(f'{node} exited with code -9 (log: ')
               for node in killed), record['message']
    assert sorted(failure.split(' (log: ')[0] for failure in record['failures']) == [
        f'{node} exited with code -9' for node in sorted(killed)]
    logs = tmp_path / 'run' / 'logs'
    for name, node in record['nodes'].items():
        if name in killed:
            assert node['stopped'] == 'had exited (-9)', name
        elif node['stopped'] != 'SIGINT (0)':
            # Each other node took the SIGINT. One that flushed to a killed peer in vain
            # and then livelocked deleting its participant (Fast DDS 2.14, seen beside a
            # SIGKILLed peer on a loaded machine: cfc_common/teardown.py) is killed when the
            # orchestrator's grace is over, as designed: said, not hidden.
            said = (logs / f'{name}.log').read_text()
            assert node['stopped'] == 'SIGKILL (-9)' and 'stopping: no acknowledgement' in said, \
                (name, node, said[-2000:])
            print(f'{name}: killed after its grace (its teardown livelocked)')
        assert not alive(node['pid'])
    bag = tmp_path / 'run' / 'bag'
    for node, dependent in killed.items():
        states = messages(bag, f'/{dependent}/vehicle_state')
        received, command = messages(bag, f'/{dependent}/command')[-1]
        last_command = stamp_ns(command)
        after = [(stamp_ns(m), m.command_timed_out) for _, m in states
                 if stamp_ns(m) > last_command]
        timed_out = [stamp for stamp, out in after if out]
        gap, after_receipt = timed_out[0] - last_command, timed_out[0] - received
        print(f'{node} killed: {dependent} braking {gap * 1e-9:.3f} s after its last '
              f"command's stamp, {after_receipt * 1e-9:.3f} s after the recorder got it")
        # The vehicle times out a command received over command_timeout (0.2 s) before one
        # of its 10 ms steps. The command carries the stamp of the state it answered, one
        # of those steps, so never less than 0.2 s before; a busy machine delays the
        # controller's answer (seen: 0.8 s), so the bound the other way is on the
        # command's receipt (the recorder's, as the vehicle's, give or take 0.3 s of
        # scheduling): every step from then on brakes. On its stamps, not on the wall: a
        # vehicle starved of the CPU (seen: 2 s beside stress-ng) brakes at its first step
        # back, stamped 2 s on.
        assert gap >= 200_000_000 and gap % 10_000_000 == 0
        late = [stamp for stamp, out in after if stamp >= received + 500_000_000 and not out]
        assert not late, f'{len(late)} steps still driving 0.5 s after the last command'
        assert states[-1][1].speed == 0.0
        assert states[-1][1].command_timed_out
    assert record['removed_shared_memory'], 'the killed participants left no files?'
    # The killed participants' own segments are gone. (A port's files and semaphores are
    # named by the port alone: any participant of other work on the machine, another
    # test's run, may have made them again since.)
    assert not [path for path in record['removed_shared_memory']
                if os.path.exists(path) and '_port' not in path]
    assert read_summary(str(bag))['/leader/odom'] >= 3 * 100 * 0.8  # the 3 s before, at least


@pytest.mark.system
@pytest.mark.timeout(KILL_TIMEOUT)
def test_sigkill_of_a_vehicle_makes_its_neighbours_brake(tmp_path):
    code, record, _ = kill_after_start(tmp_path, 'f1.vehicle_sim')
    assert code == 1 and 'f1.vehicle_sim exited with code -9' in record['message']
    bag = tmp_path / 'run' / 'bag'
    received, last = messages(bag, '/f1/odom')[-1]
    last_state = stamp_ns(last)
    commands = messages(bag, '/f2/command')
    braking = [(t, stamp_ns(m)) for t, m in commands
               if stamp_ns(m) > last_state and m.throttle_force == -50.0]
    (sent, braked), = braking[:1]
    print(f'f1 vehicle killed: f2 braking {(braked - last_state) * 1e-9:.3f} s (stamps), '
          f"{(sent - received) * 1e-9:.3f} s (the recorder's receipts) after the last state "
          f'of f1')
    # Stale once f1's last state was received over stale_timeout (0.45 s) before one of
    # f2's steps, judged on the follower's clock at receipt. The stamps lead the wall
    # clock by under half a step, but a busy machine delays f2's own states to it: the
    # stamps' gap is 0.45 s less that delay. The recorder receives both messages as the
    # follower does (give or take 0.1 s of scheduling on a busy machine).
    assert sent - received > 350_000_000
    # And it follows the timeout, not the run's end: within a few of f2's steps on a quiet
    # machine (0.5-0.7 s of stamps), about 1 s seen on a loaded one. The bound is loose on
    # purpose: the law is the lower one, the latency is a benchmark's.
    assert braked - last_state <= 3_000_000_000
    assert messages(bag, '/f2/vehicle_state')[-1][1].speed < 0.5
    assert all(m.throttle_force == -50.0 for _, m in commands if stamp_ns(m) > braked)


@pytest.mark.system
@pytest.mark.timeout(150)
def test_hostile_commands_are_not_obeyed_and_hostile_states_are_dropped(
        tmp_path, ros_domain):
    # Ended by a Ctrl-C once the rogue has left; the time limit only if a busy machine
    # took longer than that (beside stress-ng 18 s once ended it before the rogue's 100
    # states were all counted).
    path = experiment_file(tmp_path, time_limit=60, diagnostics_rate=100)
    process = start_and_wait_for_the_leader(path)
    try:
        record = json.loads((tmp_path / 'run' / 'run.json').read_text())
        env = dict(os.environ, ROS_DOMAIN_ID=str(record['domain_id']),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        # The orchestrator's error naming the rogue, read from its stderr as it comes.
        named = threading.Event()

        def watch():
            for line in process.stderr:
                if 'ERROR: /rogue publishes on /f1/command' in line:
                    named.set()

        threading.Thread(target=watch, daemon=True).start()
        rogue = subprocess.Popen([sys.executable, '-c', ROGUE], env=env, text=True,
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE)
        try:
            # It stays until the orchestrator has named it (its participant may have missed
            # the first announcements on a busy machine; the next come every few seconds).
            assert rogue.stdout.readline().strip() == 'SENT', rogue.stderr.read()
            assert named.wait(timeout=60), 'the orchestrator never named the rogue'
            rogue.stdin.write('leave\n')
            rogue.stdin.flush()
            assert rogue.wait(timeout=30) == 0, rogue.stderr.read()
        finally:
            if rogue.poll() is None:
                rogue.kill()
                rogue.wait()
        # Once the vehicle obeys its follower again, a second of that, then Ctrl-C (the
        # time limit ends the run first if the machine was slow to get here).
        log = tmp_path / 'run' / 'logs' / 'f1.vehicle_sim.log'
        deadline = time.monotonic() + 60
        while 'obeying /f1/follower again' not in log.read_text() \
                and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        stopped = process.poll() is None
        if stopped:
            process.send_signal(signal.SIGINT)
        code = process.wait(timeout=90)
    finally:
        stop_run(process)  # Ctrl-C first: a killed cfc-run would leave its nodes running
    run = tmp_path / 'run'
    bag = run / 'bag'
    record = json.loads((run / 'run.json').read_text())
    # Ended by the Ctrl-C, or by its time limit: before the test got here, or as the
    # Ctrl-C came (seen beside stress-ng: the limit ended the run first, exit 0).
    assert (code, record['status']) in ({(130, 'interrupted'), (0, 'time limit')} if stopped
                                        else {(0, 'time limit')}), (code, record['message'])
    # The orchestrator named the intruder; the vehicle ignored its 100 commands (their
    # 75 NaN and inf ones never reached the model: nothing was dropped there) and, while
    # it published, every command: the command timed out and the vehicle braked, then
    # obeyed its follower again once the rogue had left.
    assert record['intruders'] == {'/f1/command': ['/rogue']}
    log = (run / 'logs' / 'f1.vehicle_sim.log').read_text()
    assert '/f1/command has publishers other than /f1/follower: /rogue' in log
    assert 'ignored a command: /rogue also publish' in log
    assert '/rogue left /f1/command: obeying /f1/follower again' in log
    # ... and said so on /diagnostics, as ERROR naming it.
    reports = [status for _, m in messages(bag, '/diagnostics') for status in m.status
               if status.name == '/f1/vehicle_sim']
    assert any(s.level == 2 and '/rogue' in s.message for s in reports)
    states = [m for _, m in messages(bag, '/f1/vehicle_state')]
    assert all(m.dropped_commands == 0 for m in states)
    # Timed out at the very start too, before the first command, and at the end, when the
    # follower stops before its vehicle: between those, it braked and recovered.
    later = [m for m in states if stamp_ns(m) > stamp_ns(states[0]) + 10**9]
    braked = next(k for k, m in enumerate(later) if m.command_timed_out)
    assert not all(m.command_timed_out for m in later[braked:])
    assert max(m.throttle_force for m in states) <= 50.0
    # Its 100 states of f2 (75 non-finite, 25 at x = 1e300) are all in the bag (the
    # recorder's depth is 1000); the follower f1 and the monitor dropped every one: the
    # rogue sent the next only once both had counted the last (they keep the latest 10
    # states of f2, which a flood beside two busy loops could overrun).
    rogue = [m for _, m in messages(bag, '/f2/odom')
             if not abs(m.pose.pose.position.x) < 1e6]
    assert len(rogue) == 100
    for topic in ('/f1/formation_force', '/formation/energy'):
        assert messages(bag, topic)[-1][1].dropped_poses == 100, topic
    # Nothing the nodes published is non-finite.
    data = read_run(str(bag))
    for name, series in data.poses.items():
        if name != 'f2':  # /f2/odom also holds the rogue's own messages
            assert np.isfinite(series).all(), name
    assert np.isfinite(data.potential_energy).all()
    for vehicle in ('leader', 'f1', 'f2'):
        for _, m in messages(bag, f'/{vehicle}/vehicle_state'):
            assert all(math.isfinite(v) for v in (m.speed, m.steering_angle, m.throttle_force,
                                                  m.friction_force, m.generalized_mass))
    for follower in ('f1', 'f2'):
        for _, m in messages(bag, f'/{follower}/formation_force'):
            assert math.isfinite(m.resultant.x) and math.isfinite(m.desired_speed)


ROGUE = """
import math, sys, time
import rclpy
from cfc_msgs.msg import FormationEnergy, FormationForce, VehicleCommand
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
rclpy.init()
node = rclpy.create_node('rogue')
commands = node.create_publisher(VehicleCommand, '/f1/command', 10)
states = node.create_publisher(Odometry, '/f2/odom', 10)
# The drop counters of the follower f1 and of the monitor, as they publish them.
dropped = {'/f1/formation_force': None, '/formation/energy': None}
for kind, topic in ((FormationForce, '/f1/formation_force'),
                    (FormationEnergy, '/formation/energy')):
    node.create_subscription(kind, topic, lambda m, t=topic: dropped.__setitem__(
        t, m.dropped_poses), qos_profile_sensor_data)


def spin_until(condition, seconds, what):
    end = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > end:
            sys.exit(f'the rogue gave up waiting {seconds} s: {what}')
        rclpy.spin_once(node, timeout_sec=0.01)


# Until the publishers have matched every subscriber (not only seen it on the graph): the
# vehicle and the recorder take /f1/command; the followers f1 and f2, the monitor and the
# recorder /f2/odom.
spin_until(lambda: commands.get_subscription_count() >= 2
           and states.get_subscription_count() >= 4 and None not in dropped.values(),
           30.0, 'its subscribers and the drop counters')
start = dict(dropped)
bad = [math.nan, math.inf, -math.inf, 1e308]
for k in range(100):
    value = bad[k % 4]
    commands.publish(VehicleCommand(throttle_force=value, steering_angle=value))
    state = Odometry()
    state.header.stamp = node.get_clock().now().to_msg()
    state.header.frame_id = 'map'
    state.pose.pose.position.x = value if value != 1e308 else 1e300
    state.pose.pose.orientation.w = 1.0
    states.publish(state)
    # The next only once both have taken and dropped this one.
    spin_until(lambda: all(dropped[t] >= start[t] + k + 1 for t in dropped), 60.0,
               f'state {k + 1} dropped by f1 and the monitor ({dropped}, from {start})')
print('SENT', flush=True)
sys.stdin.readline()  # stay until the test has seen the orchestrator name this node
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.system
@pytest.mark.timeout(200)
def test_two_runs_side_by_side_do_not_see_each_other(tmp_path):
    # The robot layout (a process per robot: less CPU beside the other run; the node
    # layout's runs are the straight run's and the SIGKILL tests').
    runs = []
    for name in ('one', 'two'):
        folder = tmp_path / name
        folder.mkdir()
        # Run one also has a scheduled fault (checked below): f1 stalls from 3 s to 5 s.
        faults = {'faults': [{'at': 3.0, 'vehicle': 'f1', 'stall': 2.0}]} \
            if name == 'one' else {}
        with open(folder / 'stderr.txt', 'wb') as stderr:
            runs.append((folder, subprocess.Popen(
                [*RUN, experiment_file(folder, time_limit=8, layout='robot', **faults),
                 '--no-progress'],
                stderr=stderr)))
    for folder, process in runs:
        code = process.wait(timeout=180)
        assert code == 0, (folder.name, code, (folder / 'stderr.txt').read_text()[-4000:])
    records = [json.loads((f / 'run' / 'run.json').read_text()) for f, _ in runs]
    assert records[0]['domain_id'] != records[1]['domain_id']
    for folder, _ in runs:
        info = yaml.safe_load((folder / 'run' / 'bag' / 'metadata.yaml').read_text())
        bag_info = info['rosbag2_bagfile_information']
        completeness = json.loads(bag_info['custom_data']['cfc_recorder_completeness'])
        offered = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
                   for t in bag_info['topics_with_message_count']}
        counts = read_summary(str(folder / 'run' / 'bag'))
        # Each topic had one publisher, and every message of it is in this run's bag:
        # the other run's nodes never joined (two publishers would interleave their
        # sequence numbers, and the counts would not add up).
        for topic in ('/leader/odom', '/f1/odom', '/f2/command', '/formation/energy'):
            assert len(offered[topic]) == 1, topic
            entry = completeness[topic]
            assert entry['received'] == entry['sent'] == counts[topic], (topic, entry)
            # On the stamps: one publisher's 10 ms grid (another run's steps would fall
            # between, on its own phase), in order, over the run's 8 s: its clock runs from
            # the leader's start, which waits for the monitor's first energy (the vehicles
            # publish from their own start), to the first progress or energy stamped 8 s
            # later, and the recording ends after the nodes stop. Under load steps are
            # merged, so the count is not the steps'.
            stamps = [stamp_ns(m) for _, m in messages(folder / 'run' / 'bag', topic)]
            assert len(stamps) == counts[topic], topic
            assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
            assert all((s - stamps[0]) % 10_000_000 == 0 for s in stamps), topic
            assert stamps[-1] - stamps[0] >= 7_900_000_000, topic
    # The fault in real time: cfc-run set f1's stall windows as the leader started (2 s
    # from 3 s after it, on the vehicle's clock); every state of f1 from 0.2 s into the
    # window (its last applied command then timed out) to its end braked, whatever the
    # machine's load: the law is on the vehicle's own stamps. Run two's f1 had none.
    windows = [re.findall(r'stall windows \[([0-9.e+]+), ([0-9.e+]+)\]',
                          (folder / 'run' / 'logs' / 'f1.log').read_text())
               for folder, _ in runs]
    assert len(windows[0]) == 1 and windows[1] == []
    start, end = (int(round(float(t) * 1e9)) for t in windows[0][0])
    assert end - start == 2_000_000_000
    states = [m for _, m in messages(runs[0][0] / 'run' / 'bag', '/f1/vehicle_state')
              if start + 210_000_000 <= stamp_ns(m) <= end]
    assert len(states) >= 5 and all(m.command_timed_out for m in states)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def formation_text(change=lambda text: text):
    return change(open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')).read())


def vehicle_text(change=lambda text: text):
    return change(open(os.path.join(CONFIG, 'vehicle.yaml')).read())


BAD = {
    'diagnostics rate over 100 Hz': (
        lambda t: {'diagnostics_rate': 150},
        r'x.yaml: diagnostics_rate must be a finite number in \[0, 100\] Hz, not 150'),
    'a gain beyond its range (the one range definition)': (
        lambda t: {'controller': {'force_gain': 500}},
        r'x.yaml: controller.force_gain must be a finite number in \[0, 100\], not 500'),
    'tf rate over 100 Hz': (
        lambda t: {'tf_rate': 150},
        r'x.yaml: tf_rate must be a finite number in \[0, 100\] Hz, not 150'),
    'settle_time, no longer a key': (
        lambda t: {'settle_time': 30}, r'x.yaml: settle_time is no longer a key'),
    'diagnostics rate not a number': (
        lambda t: {'diagnostics_rate': 'fast'},
        r"x.yaml: diagnostics_rate must be a finite number in \[0, 100\] Hz, not 'fast'"),
    'missing formation file': (
        lambda t: {'formation': str(t / 'nowhere.yaml')}, 'nowhere.yaml: cannot read'),
    'malformed formation YAML': (
        lambda t: {'formation': write(t, 'f.yaml', 'leader: leader\npositions: {f1: [1\n')},
        r'f.yaml: malformed YAML \(line \d+\)'),
    'unknown experiment key (a typo)': (
        lambda t: {'dampng': True}, r"x.yaml: unknown key 'dampng' \(did you mean 'damping'"),
    'unknown vehicle in an edge': (
        lambda t: {'formation': write(t, 'f.yaml', formation_text(
            lambda s: s.replace('vehicles: [f1, f2]', 'vehicles: [f1, f9]')))},
        r"f.yaml: edges\[3\]: unknown vehicle 'f9'"),
    'duplicate vehicle name': (
        lambda t: {'formation': write(t, 'f.yaml', formation_text(
            lambda s: s.replace('  f2: [', '  f1: [', 1)))},
        r"f.yaml: duplicate key 'f1' \(line \d+\)"),
    'negative spring': (
        lambda t: {'formation': write(t, 'f.yaml', formation_text(
            lambda s: s.replace('k: 1.0', 'k: -2.0', 1)))},
        r'f.yaml: edges\[1\].k must be a finite number in \[0, 10000\], not -2'),
    'non-finite damper': (
        lambda t: {'formation': write(t, 'f.yaml', formation_text(
            lambda s: s.replace('c: 0.2', 'c: .nan', 1)))},
        r'f.yaml: edges\[1\].c must be a finite number in \[0, 10000\], not nan'),
    'zero gain': (
        lambda t: {'controller': {'heading_gain': 0.0}},
        r'x.yaml: controller.heading_gain must be a finite number in \[1e-06, 100\], not 0'),
    'negative gain': (
        lambda t: {'speed_loop': {'proportional_gain': -1.0}},
        r'x.yaml: speed_loop.proportional_gain must be a finite number in \[0, 1e\+06\], not -'),
    'fewer than two waypoints': (
        lambda t: {'trajectory': write(t, 'w.yaml', 'frame_id: map\nwaypoints: [[0, 0]]\n')},
        r'w.yaml: waypoints: at least two are needed, got 1'),
    'duplicate consecutive waypoints': (
        lambda t: {'trajectory': write(t, 'w.yaml',
                                       'frame_id: map\nwaypoints: [[0, 0], [5, 0], [5, 0]]\n')},
        r'w.yaml: waypoint 3 \(5.0, 0.0\) repeats waypoint 2'),
    'non-finite waypoint': (
        lambda t: {'trajectory': write(t, 'w.yaml',
                                       'frame_id: map\nwaypoints: [[0, 0], [.inf, 0]]\n')},
        r'w.yaml: waypoint 2 \(inf, 0.0\): coordinates must be finite'),
    'waypoint inside the turning circle': (
        lambda t: {'trajectory': os.path.join(CONFIG, 'trajectories',
                                              'refused_inside_turning_circle.yaml')},
        r'refused_inside_turning_circle.yaml: waypoint 3 .* inside the turning circle'),
    'steering limit at 90 degrees': (
        lambda t: {'vehicle': write(t, 'v.yaml', vehicle_text(lambda s: s.replace(
            '0.5235987755982988', '1.5707963267948966')))},
        r'v.yaml: max_steering_angle must be below pi/2'),
}


@pytest.mark.parametrize('case', sorted(BAD))
def test_bad_input_table(tmp_path, case):
    change, message = BAD[case]
    path = experiment_file(tmp_path, name='x', **change(tmp_path))
    code, _, err = call_main(run_main, 'cfc-run', path)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert re.search(message, lines[0]), lines[0]
    assert lines[0].startswith('cfc-run: /')  # the file is named by its path
    assert not (tmp_path / 'run').exists()
