"""
One experiment across two hosts: two network namespaces joined by a veth pair.

The test makes the namespaces itself (addresses in 10.231.x only inside them, a route
for the discovery multicast, Fast DDS on UDP alone so that every message crosses the
pair) and deletes them by name at the end. One side runs the recorder, the monitor, the
lockstep clock, the leader and f1, the other f2, each through ``scripts/cfc-run --nodes``
with ``--discovery subnet`` on the same domain: the bag on the first side must hold every
robot's topics, and the lockstep run must give exactly the formation of a single-host
lockstep run (here the direct engine's, which is the same message for message).
Skipped, with the reason, where namespaces cannot be made (not root, no ``ip``).
"""

import json
import os
import shutil
import signal
import subprocess
from xml.etree import ElementTree

from cfc_bringup.experiment import load_experiment
from cfc_bringup.nodes import (dds_profile_environment, discovery_environment,
                               experiment_nodes, select_nodes)
from cfc_bringup.run_main import main
from helpers.cli import call_main
import pytest
from test_direct import assert_identical
from test_system import experiment_file, RUN, stop_run
import yaml

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SIDE_A = ['/cfc_recorder', '/leader/*', '/f1/*', '/formation_monitor', '/lockstep_clock']
SIDE_B = ['/f2/*']


def _ip(*args):
    return subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts():
    """Make two network namespaces joined by a veth pair; yield their names."""
    if os.geteuid() != 0 or shutil.which('ip') is None:
        pytest.skip('network namespaces need root and the ip command (iproute2)')
    tag = os.getpid() % 100000
    hosts = [f'cfc{tag}a', f'cfc{tag}b']
    links = [f'cfv{tag}a', f'cfv{tag}b']
    made = []
    try:
        for host in hosts:
            if _ip('netns', 'add', host).returncode != 0:
                pytest.skip(f'cannot make network namespace {host} here')
            made.append(host)
        steps = [('link', 'add', links[0], 'type', 'veth', 'peer', 'name', links[1])]
        for index, (host, link) in enumerate(zip(hosts, links)):
            steps += [('link', 'set', link, 'netns', host),
                      ('-n', host, 'addr', 'add', f'10.231.{tag % 250}.{index + 1}/24',
                       'dev', link),
                      ('-n', host, 'link', 'set', 'lo', 'up'),
                      ('-n', host, 'link', 'set', link, 'up'),
                      # SPDP multicast needs a route; a new namespace has none.
                      ('-n', host, 'route', 'add', '224.0.0.0/4', 'dev', link)]
        for step in steps:
            done = _ip(*step)
            assert done.returncode == 0, f'ip {" ".join(step)}: {done.stderr}'
        yield hosts
    finally:
        for host in made:
            _ip('netns', 'del', host)  # takes its end of the veth pair with it


@pytest.mark.system
@pytest.mark.timeout(420)
def test_one_lockstep_run_across_two_hosts_records_every_robot(two_hosts, tmp_path,
                                                               ros_domain, reference):
    path, alone = reference  # the direct engine's run of the same experiment
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)  # --discovery subnet says it
    sides = []
    for host, nodes, name in zip(two_hosts, (SIDE_A, SIDE_B), ('a', 'b')):
        sides.append(subprocess.Popen(
            ['ip', 'netns', 'exec', host, *RUN, path, '--clock', 'lockstep',
             '--discovery', 'subnet',
             '--domain-id', str(ros_domain.domain_id), '--nodes', *nodes,
             '--output', str(tmp_path / name), '--no-progress'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    try:
        outputs = [side.communicate(timeout=360) for side in sides]
    finally:
        for side in sides:  # a failed side: stopped as a user would, its nodes with it
            stop_run(side)
    for side, (_, err) in zip(sides, outputs):
        assert side.returncode == 0, err[-3000:]
    assert 'discovery subnet (from --discovery)' in outputs[0][1]
    assert 'this host runs /f2/follower, /f2/vehicle_sim' in outputs[1][1]
    assert not (tmp_path / 'b' / 'bag').exists()  # the other host records nothing
    # Lockstep: every message of every robot, the same as on one host (the reference has
    # every step: test_lockstep checks its counts).
    assert_identical(tmp_path / 'a', alone)


@pytest.mark.parametrize('choice, environ, variables, text', [
    (None, {}, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, 'discovery localhost'),
    ('subnet', {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
     {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 'discovery subnet (from --discovery)'),
    (None, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, {},
     'from the environment: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET'),
    (None, {'ROS_STATIC_PEERS': '192.168.1.7'}, {}, 'ROS_STATIC_PEERS=192.168.1.7')])
def test_discovery_is_asked_for_or_taken_from_the_environment(choice, environ, variables,
                                                              text):
    got, said = discovery_environment(choice, environ)
    assert got == variables and text in said


@pytest.mark.parametrize('environ, variables, text', [
    ({}, {'FASTRTPS_DEFAULT_PROFILES_FILE': os.path.join(TOP, 'config', 'fastdds.xml')},
     'Fast DDS profile ' + os.path.join(TOP, 'config', 'fastdds.xml')),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}, {},
     'Fast DDS profile /mine.xml (from FASTRTPS_DEFAULT_PROFILES_FILE)'),
    ({'FASTDDS_DEFAULT_PROFILES_FILE': '/mine.xml'}, {},
     'Fast DDS profile /mine.xml (from FASTDDS_DEFAULT_PROFILES_FILE)')])
def test_the_nodes_take_the_projects_dds_profile_unless_one_is_named(environ, variables,
                                                                     text):
    assert dds_profile_environment(environ) == (variables, text)


def test_the_dds_profile_asks_for_acknowledgements_every_fifth_of_a_second():
    # The one setting it makes, in the schema Fast DDS 2.x reads (a default writer profile).
    namespace = {'dds': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ElementTree.parse(os.path.join(TOP, 'config', 'fastdds.xml')).getroot()
    writers = root.findall('dds:profiles/dds:data_writer', namespace)
    assert [writer.get('is_default_profile') for writer in writers] == ['true']
    period = writers[0].find('dds:times/dds:heartbeatPeriod', namespace)
    assert (int(period.find('dds:sec', namespace).text),
            int(period.find('dds:nanosec', namespace).text)) == (0, 200_000_000)


@pytest.mark.parametrize('args, message', [
    (['--discovery', 'planet'], "invalid choice: 'planet'"),
    (['--nodes', '/f9/*', '--domain-id', '7'], '--nodes /f9/*: no node of the experiment'),
    (['--nodes', '/f2/*'], '--nodes needs --domain-id'),
    (['--engine', 'direct', '--nodes', '/f2/*'], 'the direct engine starts no nodes')])
def test_bad_host_options_are_one_line_and_exit_2(tmp_path, args, message):
    path = experiment_file(tmp_path, time_limit=2)
    code, _, err = call_main(main, 'cfc-run', path, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / 'run').exists()


def test_the_nodes_of_an_experiment_are_named_as_on_the_graph(tmp_path):
    experiment = load_experiment(experiment_file(tmp_path, clock='lockstep'))
    assert experiment_nodes(experiment) == [
        '/cfc_recorder', '/leader/vehicle_sim', '/f1/vehicle_sim', '/f2/vehicle_sim',
        '/f1/follower', '/f2/follower', '/formation_monitor', '/leader/leader',
        '/lockstep_clock']
    assert select_nodes(experiment, ['/f2/*', '/cfc_*']) == [
        '/cfc_recorder', '/f2/vehicle_sim', '/f2/follower']


@pytest.mark.system
@pytest.mark.timeout(240)
def test_a_host_whose_peers_stop_mid_run_fails_with_the_reason(two_hosts, tmp_path,
                                                               ros_domain):
    # The host running f2 must not wait for ever once a user stops the other with Ctrl-C.
    path = experiment_file(tmp_path, time_limit=120)  # real time: no lockstep clock
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    sides = [subprocess.Popen(
        ['ip', 'netns', 'exec', host, *RUN, path, '--discovery', 'subnet',
         '--domain-id', str(ros_domain.domain_id), '--nodes', *nodes,
         '--output', str(tmp_path / name), '--no-progress'],
        env=env, stderr=subprocess.PIPE, text=True)
        for host, nodes, name in zip(two_hosts, (SIDE_A[:-1], SIDE_B), ('a', 'b'))]
    other, here = sides
    try:
        said = []
        for line in other.stderr:
            said.append(line)
            if 'starting the leader' in line:
                break
        assert other.poll() is None, ''.join(said)
        other.send_signal(signal.SIGINT)
        _, rest = other.communicate(timeout=120)
        assert other.returncode == 130, rest[-3000:]
        try:
            _, err = here.communicate(timeout=120)
        except subprocess.TimeoutExpired as error:
            # Seen now and then, on a quiet machine too: this host ran on for 120 s after
            # its peers had left, its follower braking on their stale states. What it
            # said, to see why.
            partial = error.stderr or b''  # what communicate read so far, as bytes
            if isinstance(partial, bytes):
                partial = partial.decode(errors='replace')
            raise AssertionError(
                "the host running f2 did not fail within 120 s of its peers' Ctrl-C; it "
                'said:\n' + partial[-4000:]) from error
    finally:
        for side in sides:
            stop_run(side)
    record = json.loads((tmp_path / 'b' / 'run.json').read_text())
    assert here.returncode == 1 and record['status'] == 'failed', err[-3000:]
    assert record['message'].startswith(
        'the nodes of this run on other hosts (/cfc_recorder, /f1/follower, ')
    assert 'left the graph at' in record['message'] and record['message'] in err
    # Its own nodes were stopped as at any end: cleanly, by SIGINT.
    assert {name: node['stopped'] for name, node in record['nodes'].items()} == {
        'f2.vehicle_sim': 'SIGINT (0)', 'f2.follower': 'SIGINT (0)'}


def test_each_node_gets_its_parameters_as_a_ros_2_parameter_file(tmp_path, ros_domain):
    # The plan alone (no process started): every node's command line names the
    # experiment's vehicle file and then its own file in the run folder, in the form
    # ros2 run and launch files take; the values are the experiment's.
    from cfc_bringup.runner import Run
    path = experiment_file(tmp_path, clock='lockstep', cruise_speed=2.0,
                           controller={'force_gain': 0.9})
    experiment = load_experiment(path)
    run = Run(experiment, str(tmp_path / 'run'))
    run.domain = ros_domain  # as execute() claims one
    os.makedirs(tmp_path / 'run' / 'logs')
    run._plan()
    commands = {process.name: process.argv for process in run.processes}
    params = tmp_path / 'run' / 'params'
    assert sorted(os.listdir(params)) == sorted(
        f'{name.strip("/").replace("/", ".")}.yaml' for name in experiment_nodes(experiment))
    follower = commands['f1.follower']
    assert follower[1:] == ['--ros-args', '-r', '__ns:=/f1', '--params-file',
                            experiment.vehicle_file, '--params-file',
                            str(params / 'f1.follower.yaml')]
    values = yaml.safe_load((params / 'f1.follower.yaml').read_text())
    assert list(values) == ['/f1/follower']
    values = values['/f1/follower']['ros__parameters']
    assert values['controller.force_gain'] == 0.9 and values['lockstep'] is True
    assert values['formation_file'] == experiment.formation_file
    leader = yaml.safe_load((params / 'leader.leader.yaml').read_text())
    assert leader['/leader/leader']['ros__parameters']['speed_profile.cruise_speed'] == 2.0
    clock = yaml.safe_load((params / 'lockstep_clock.yaml').read_text())
    assert clock == {'/lockstep_clock': {'ros__parameters': {
        'participants': ['/formation_monitor'], 'lagging': ['/cfc_recorder'],
        'end_time': 60.0}}}
    assert experiment.vehicle_file not in commands['lockstep_clock']
