"""cfc_msgs: every type crosses DDS between two processes field for field; bad .msg fails."""

import json
import os
import shutil
import subprocess
import sys

from helpers.ros_messages import fill_sample, message_types, to_plain
import pytest

TEST_DIR = os.path.dirname(os.path.abspath(__file__))
TOP = os.path.dirname(TEST_DIR)
VENV = os.path.join(TOP, '.venv')


def test_every_type_has_comments_and_units():
    msg_dir = os.path.join(TOP, 'src', 'cfc_msgs', 'msg')
    for name in os.listdir(msg_dir):
        with open(os.path.join(msg_dir, name)) as handle:
            lines = [line.strip() for line in handle if line.strip()]
        fields = [i for i, line in enumerate(lines) if not line.startswith('#')]
        assert fields, name
        for i in fields:
            assert i > 0 and lines[i - 1].startswith('#'), f'{name}: {lines[i]} has no comment'


def test_every_cfc_type_crosses_processes_field_for_field(ros_domain):
    env = ros_domain.env()
    publisher = subprocess.Popen(
        [sys.executable, '-m', 'helpers.msg_echo', 'pub', 'cfc_msgs'], cwd=TEST_DIR, env=env,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert publisher.stdout.readline().strip() == 'PUBLISHED'
        subscriber = subprocess.run(
            [sys.executable, '-m', 'helpers.msg_echo', 'sub', 'cfc_msgs', '30'], cwd=TEST_DIR,
            env=env, capture_output=True, text=True, timeout=60)
    finally:
        publisher.stdin.close()
        publisher.wait(timeout=10)
    received = json.loads(subscriber.stdout)
    types = message_types('cfc_msgs.msg')
    # Every .msg of the package, and each of them crossed (counted apart from the module).
    names = sorted(name[:-len('.msg')] for name in
                   os.listdir(os.path.join(TOP, 'src', 'cfc_msgs', 'msg')))
    assert len(names) == 13
    assert [message_type.__name__ for message_type in types] == names
    assert sorted(received) == names
    for seed, message_type in enumerate(types, start=1):
        expected = to_plain(fill_sample(message_type(), seed))
        assert received[message_type.__name__] == expected, message_type.__name__
    assert subscriber.returncode == 0


def test_sample_filling_reaches_nested_sequences():
    from cfc_msgs.msg import FormationForce
    sample = to_plain(fill_sample(FormationForce()))
    assert len(sample['edges']) == 2
    assert sample['edges'][0]['neighbour'] != sample['edges'][1]['neighbour']
    assert sample['edges'][1]['damper']['y'] != 0.0


@pytest.mark.system
@pytest.mark.timeout(300)
def test_malformed_msg_fails_the_build_with_the_generators_message(tmp_path):
    source = tmp_path / 'cfc_msgs'
    shutil.copytree(os.path.join(TOP, 'src', 'cfc_msgs'), source)
    with open(source / 'msg' / 'VehicleCommand.msg', 'a') as handle:
        handle.write('float64 throttle force with spaces\n')
    env = dict(os.environ, AMENT_PREFIX_PATH=VENV, CMAKE_PREFIX_PATH=VENV)
    build = tmp_path / 'build'
    configure = subprocess.run(
        ['cmake', '-S', str(source), '-B', str(build), '-DBUILD_TESTING=OFF',
         f'-DPython3_EXECUTABLE={VENV}/bin/python', f'-DCMAKE_INSTALL_PREFIX={tmp_path}/i'],
        env=env, capture_output=True, text=True)
    result = configure
    if configure.returncode == 0:
        result = subprocess.run(['cmake', '--build', str(build)], env=env,
                                capture_output=True, text=True)
    assert result.returncode != 0
    output = result.stdout + result.stderr
    # rosidl_adapter's own message, naming the type and the offending line.
    assert "Error processing 'float64 throttle force with spaces'" in output, output[-2000:]
    assert 'cfc_msgs/VehicleCommand' in output
