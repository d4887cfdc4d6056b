"""The whole multi-process system, started by scripts/cfc-run exactly as a user starts it."""

import json
import os
import signal
import subprocess
import sys
import time

from cfc_tools.bag import read_summary
import pytest
from rosbags.highlevel import AnyReader

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(TOP, 'config')
RUN = [sys.executable, os.path.join(TOP, 'scripts', 'cfc-run')]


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


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.timeout(300)
def test_three_robot_wedge_straight_line_recorded_run(tmp_path):
    path = experiment_file(tmp_path, time_limit=45, settle_time=30)
    result = subprocess.run([*RUN, path, '--no-progress'], capture_output=True, text=True,
                            timeout=280)
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / 'run'
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'time limit' and record['failures'] == []
    assert all(not alive(node['pid']) for node in record['nodes'].values())
    metrics = json.loads((run / 'metrics.json').read_text())
    print(f'multi-process wedge3 straight: free-length error RMS after 30 s '
          f'{metrics["free_length_error_rms_after_settling"]:.4f} m, min separation '
          f'{metrics["min_separation"]:.2f} m, PE peak {metrics["potential_energy_peak"]:.3f} J')
    assert metrics['free_length_error_rms_after_settling'] <= 0.10
    assert metrics['min_separation'] >= 1.0
    assert metrics['duration'] >= 40.0
    counts = read_summary(str(run / 'bag'))
    assert counts == {topic: count for topic, count in metrics['messages_per_topic'].items()
                      if topic in counts}
    for vehicle in ('leader', 'f1', 'f2'):
        for topic in ('pose', 'odom', 'vehicle_state', 'command'):
            assert counts[f'/{vehicle}/{topic}'] > 3000, (vehicle, topic)
    for topic in ('/f1/formation_force', '/f2/formation_force', '/formation/energy',
                  '/leader/progress', '/formation/markers'):
        assert counts[topic] > 100, topic
    assert counts['/leader/path'] == 1  # latched, recorded although published first
    for figure in ('positions', 'potential_energy', 'free_length_errors'):
        assert (run / 'figures' / f'{figure}.png').stat().st_size > 10_000
    assert sorted(os.listdir(run / 'logs')) == sorted(
        f'{name}.log' for name in record['nodes'])
    with AnyReader([run / 'bag']) as reader:  # a standard reader opens the bag
        assert {c.msgtype for c in reader.connections} >= {
            'cfc_msgs/msg/FormationEnergy', 'cfc_msgs/msg/VehicleCommand',
            'nav_msgs/msg/Odometry', 'visualization_msgs/msg/MarkerArray'}


@pytest.mark.timeout(120)
def test_sigint_mid_run_stops_everything_and_keeps_the_bag(tmp_path):
    path = experiment_file(tmp_path)
    process = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE,
                               text=True)
    try:
        for line in process.stderr:
            if 'starting the leader' in line:
                break
        time.sleep(3.0)
        process.send_signal(signal.SIGINT)
        started = time.monotonic()
        assert process.wait(timeout=60) == 130
        assert time.monotonic() - started < 30
    finally:
        if process.poll() is None:
            process.kill()
    run = tmp_path / 'run'
    record = json.loads((run / 'run.json').read_text())
    assert record['status'] == 'interrupted'
    assert all(not alive(node['pid']) for node in record['nodes'].values())
    assert (run / 'bag' / 'metadata.yaml').exists()
    assert read_summary(str(run / 'bag'))['/leader/pose'] > 100


@pytest.mark.parametrize('arguments, message', [
    (['missing.yaml'], 'missing.yaml: cannot read'),
    (['--domain-id', '250'], '--domain-id 250 is out of range'),
    (['--time-limit', '-1'], '--time-limit must be > 0'),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, arguments, message):
    os.chdir(tmp_path)
    if arguments[0] != 'missing.yaml':
        arguments = [experiment_file(tmp_path), *arguments]
    result = subprocess.run([*RUN, *arguments], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'run').exists()


def test_bad_formation_in_an_experiment_names_the_file(tmp_path):
    broken = tmp_path / 'broken.yaml'
    broken.write_text(open(os.path.join(CONFIG, 'formations', 'wedge3.yaml')).read()
                      .replace('k: 1.0', 'k: -1.0', 1))
    result = subprocess.run([*RUN, experiment_file(tmp_path, formation=str(broken))],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip() == (f'cfc-run: {broken}: edges[1].k must be >= 0, not -1')
    assert not (tmp_path / 'run').exists()


def test_an_existing_run_is_refused_unless_overwrite(tmp_path):
    (tmp_path / 'run').mkdir()
    (tmp_path / 'run' / 'run.json').write_text('{}')
    path = experiment_file(tmp_path, time_limit=1)
    result = subprocess.run([*RUN, path], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert 'already holds a run (use --overwrite' in result.stderr
    assert (tmp_path / 'run' / 'run.json').read_text() == '{}'
