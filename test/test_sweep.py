"""
Sweeps and tuning (cfc_sweep).

The spec's points and refusals, the results table, and the real thing: a sweep on this
machine interrupted and resumed, the same sweep on a real Dask scheduler with two
workers (one killed mid-sweep), a tuning study.
"""

import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time

from cfc_bringup.experiment import load_experiment, seeded_errors
from cfc_bringup.portable import write_files
from cfc_core.formation import load_formation
from cfc_sweep import sweep_main, tune_main
from cfc_sweep.results import flatten, write_results
from cfc_sweep.spec import load_spec, point_files, SpecError
from cfc_sweep.tune import best_trial, load_tune_spec
from helpers.cli import call_main
import pytest
from test_system import CONFIG

TOP = os.path.dirname(CONFIG)

VENV = os.path.dirname(sys.executable)
SHORT_PATH = 'name: short\nframe_id: map\nwaypoints:\n  - [0.0, 0.0]\n  - [20.0, 0.0]\n'


def write_experiment(tmp_path, **settings):
    """Write a short base experiment (a 20 m line, about 12 s) under tmp_path/config."""
    (tmp_path / 'config' / 'experiments').mkdir(parents=True, exist_ok=True)
    (tmp_path / 'config' / 'trajectories').mkdir(exist_ok=True)
    (tmp_path / 'config' / 'trajectories' / 'short.yaml').write_text(SHORT_PATH)
    values = {'formation': os.path.join(CONFIG, 'formations', 'wedge3.yaml'),
              'trajectory': 'trajectories/short.yaml',
              'vehicle': os.path.join(CONFIG, 'vehicle.yaml'), 'cruise_speed': 2.0,
              'time_limit': 25, **settings}
    path = tmp_path / 'config' / 'experiments' / 'short.yaml'
    path.write_text(''.join(f'{key}: {json.dumps(value)}\n' for key, value in values.items()))
    return str(path)


def write_spec(tmp_path, text, name='spec.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_a_grid_is_every_combination_times_the_seeds(tmp_path):
    write_experiment(tmp_path)
    spec = load_spec(write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\n'
        'vary:\n  cruise_speed: [1.5, 2.0, 2.5]\n  formation.leader-f1.k: [0.5, 2.0]\n'
        'seeds: 2\n')))
    assert spec.keys == ('cruise_speed', 'formation.f1-leader.k')  # either way round
    assert len(spec.points) == 3 * 2 * 2
    assert [p.id for p in spec.points[:4]] == ['p1-s1', 'p1-s2', 'p2-s1', 'p2-s2']
    assert [(p.values['cruise_speed'], p.values['formation.f1-leader.k'], p.seed)
            for p in spec.points[:4]] == [(1.5, 0.5, 1), (1.5, 0.5, 2), (1.5, 2.0, 1),
                                          (1.5, 2.0, 2)]


def test_a_latin_hypercube_puts_one_sample_in_each_stratum_of_every_key(tmp_path):
    write_experiment(tmp_path)
    spec = load_spec(write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\n'
        'vary:\n  cruise_speed: {low: 1.0, high: 3.0}\n'
        '  formation.k_t: {low: 0.1, high: 10.0, log: true}\n'
        'samples: 8\nsample_seed: 4\n')))
    speeds = [p.values['cruise_speed'] for p in spec.points]
    constants = [p.values['formation.k_t'] for p in spec.points]
    assert sorted(int((s - 1.0) / 2.0 * 8) for s in speeds) == list(range(8))
    assert sorted(int(math.log(c / 0.1) / math.log(100.0) * 8) for c in constants) == \
        list(range(8))
    again = load_spec(spec.source)
    assert [p.values for p in again.points] == [p.values for p in spec.points]  # repeatable


def test_a_point_is_a_self_contained_experiment_with_its_values(tmp_path):
    write_experiment(tmp_path, controller={'heading_gain': 1.5})
    spec = load_spec(write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\n'
        'vary:\n  formation.k: [3.0]\n  formation.f2-leader.c: [0.7]\n'
        '  formation.f1-leader.k_t: [4.5]\n  formation.vehicle_repulsion.gain: [2.0]\n'
        '  controller.force_gain: [0.9]\n  time_limit: [30]\n'
        'seeds: 2\n')))
    for point in spec.points:
        top = tmp_path / point.id
        experiment = load_experiment(write_files(point_files(spec, point), str(top)))
        assert experiment.formation_file.startswith(str(top))  # nothing of the base's
        assert experiment.trajectory_file.startswith(str(top))
        edges = {(e.a, e.b): e for e in experiment.formation.edges}
        assert [e.spring_constant for e in edges.values()] == [3.0, 3.0, 3.0]
        assert [edges[key].damping for key in sorted(edges)] == [0.2, 0.2, 0.7]
        wedge = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
        assert {s.follower: s.constant for s in experiment.formation.torsional_springs} == \
            {'f1': 4.5, 'f2': wedge.torsional_springs[1].constant}
        assert experiment.formation.vehicle_repulsion.gain == 2.0
        assert (experiment.controller.force_gain, experiment.controller.heading_gain) == \
            (0.9, 1.5)
        assert experiment.time_limit == 30.0 and experiment.engine == 'direct'
        expected = seeded_errors(experiment.formation, point.seed)
        assert experiment.initial_errors == {name: tuple(offset)
                                             for name, offset in expected.items()}


def test_the_scale_key_scales_every_place_and_so_every_free_length(tmp_path):
    write_experiment(tmp_path)
    spec = load_spec(write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\nvary:\n  formation.scale: [0.6, 2.0]\n')))
    wedge = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
    for point, scale in zip(spec.points, (0.6, 2.0)):
        formation = load_experiment(write_files(point_files(spec, point),
                                                str(tmp_path / point.id))).formation
        for name, place in wedge.positions.items():
            assert formation.positions[name] == pytest.approx(tuple(scale * c for c in place))
        for edge, base in zip(formation.edges, wedge.edges):
            assert edge.desired_length == pytest.approx(scale * base.desired_length)


@pytest.mark.parametrize('text, message', [
    ('vary:\n  formation.scale: [1.0, 0.0]\n',
     r'vary: formation.scale=0: formation.scale must be a finite number in \(0, 10\]'),
    ('vary:\n  cruise_sped: [2.0]\n', r"vary: unknown key 'cruise_sped' \(did you mean "
     r"'cruise_speed'\?\)"),
    ('vary:\n  formation.k: [1.0, -1.0]\n', r'vary: formation.k=-1: .*k must be a finite '
     r'number in \[0, 10000\], not -1.0$'),
    ('vary:\n  cruise_speed: [2.0, 9.0]\n', r'vary: cruise_speed=9: .*cruise_speed'),
    ('vary:\n  cruise_speed: []\n', r'vary.cruise_speed: an empty list$'),
    ('vary:\n  cruise_speed: {low: 3.0, high: 2.0}\nsamples: 4\n',
     r'vary.cruise_speed: low \(3\) is above high \(2\)$'),
    ('vary:\n  cruise_speed: [2.0, fast]\n',
     r"vary.cruise_speed\[1\] must be a finite number, not 'fast'$"),
    ('vary:\n  cruise_speed: {low: 1.0, high: 2.0}\n', r'samples: ranges need'),
    ('vary:\n  cruise_speed: [2.0]\n  time_limit: {low: 10, high: 20}\nsamples: 2\n',
     r'not both$'),
    ('vary:\n  cruise_speed: [2.0]\nseeds: 0\n', r'seeds must be an integer in \[1, '),
    ('vary:\n  formation.f1-f9.k: [1.0]\n', r"unknown key 'formation.f1-f9.k'"),
    ('vary:\n  cruise_speed: [2.0]\nengine: fast\n', r'engine must be one of direct, ros'),
    ('varies:\n  cruise_speed: [2.0]\n', r"unknown key 'varies' \(did you mean 'vary'\?\)"),
])
def test_bad_specs_are_refused_before_anything_is_written(tmp_path, text, message):
    write_experiment(tmp_path)
    spec = write_spec(tmp_path, 'experiment: config/experiments/short.yaml\n' + text)
    with pytest.raises(SpecError, match=message):
        load_spec(spec)
    code, out, err = call_main(sweep_main.main, 'cfc-sweep', spec, '--output',
                               tmp_path / 'out')
    assert code == 2 and out == ''
    assert err.startswith(f'cfc-sweep: {spec}: ') and err.count('\n') == 1
    assert not (tmp_path / 'out').exists()


def test_an_unreachable_scheduler_is_one_line_after_a_bounded_wait(tmp_path):
    write_experiment(tmp_path)
    spec = write_spec(tmp_path, 'experiment: config/experiments/short.yaml\n'
                      'vary:\n  cruise_speed: [2.0]\n')
    with socket.socket() as free:  # a port nobody listens on
        free.bind(('127.0.0.1', 0))
        port = free.getsockname()[1]
    started = time.monotonic()
    code, _, err = call_main(sweep_main.main, 'cfc-sweep', spec, '--scheduler',
                             f'tcp://127.0.0.1:{port}', '--connect-timeout', '1',
                             '--output', tmp_path / 'out')
    assert code == 2 and time.monotonic() - started < 30.0
    assert err.startswith(f'cfc-sweep: --scheduler tcp://127.0.0.1:{port}: cannot reach '
                          'the scheduler within 1 s') and err.count('\n') == 1
    assert not (tmp_path / 'out').exists()


def test_the_matrix_refuses_an_unreachable_scheduler_before_writing(tmp_path):
    from cfc_bringup import matrix
    with socket.socket() as free:
        free.bind(('127.0.0.1', 0))
        port = free.getsockname()[1]
    code, _, err = call_main(matrix.main, 'cfc-matrix', '--short', '--scheduler',
                             f'tcp://127.0.0.1:{port}', '--connect-timeout', '1',
                             '--output', tmp_path / 'matrix')
    assert code == 2 and err.count('\n') == 1
    assert err.startswith(f'cfc-matrix: --scheduler tcp://127.0.0.1:{port}: cannot reach')
    assert not (tmp_path / 'matrix').exists()


@pytest.mark.parametrize('text, message', [
    ('objective: {metric: x, direction: up}\ntrials: 2\n', 'objective.direction must be'),
    ("objective: {metric: x}\nconstraints: ['x > 1']\ntrials: 2\n",
     r'constraints\[0\] must read'),
    ('objective: {metric: x}\ntrials: 0\n', 'trials must be an integer >= 1'),
    ('objective: {metric: x}\nsampler: grid\ntrials: 2\n',
     'sampler must be one of tpe, random'),
    ('objective: {metric: x}\ntrials: 2\ntune:\n  cruise_speed: [1.0]\n',
     "duplicate key 'tune'"),
])
def test_bad_tuning_specs_are_refused(tmp_path, text, message):
    write_experiment(tmp_path)
    spec = write_spec(tmp_path, 'experiment: config/experiments/short.yaml\n'
                      'tune:\n  cruise_speed: {low: 1.0, high: 2.0}\n' + text)
    code, out, err = call_main(tune_main.main, 'cfc-tune', spec, '--output', tmp_path / 'o')
    assert code == 2 and out == '' and err.count('\n') == 1
    assert re.search(message, err), err
    with pytest.raises(SpecError):
        load_tune_spec(spec)


def test_the_results_table_flattens_the_metrics_and_keeps_the_points_order(tmp_path):
    assert flatten({'a': 1.0, 'b': {'f1': {'lag': 2.0}}, 'c': [1, 2], 'd': None}) == \
        {'a': 1.0, 'b.f1.lag': 2.0, 'c': '[1, 2]', 'd': None}
    points = [{'id': 'p1-s1', 'seed': 1, 'values': {'k': 0.5}},
              {'id': 'p2-s1', 'seed': 1, 'values': {'k': 1.0}}]
    runs = {'p2-s1': {'status': 'completed', 'exit_code': 0, 'wall_time': 1.5, 'host': 'h',
                      'metrics': {'settling_time': 3.25, 'lag': {'f1': 0.5}}}}
    write_results(str(tmp_path), ['k'], points, runs)
    with open(tmp_path / 'results.csv') as handle:
        rows = list(csv.DictReader(handle))
    assert [row['id'] for row in rows] == ['p1-s1', 'p2-s1']
    assert rows[0]['status'] == 'pending' and rows[0]['settling_time'] == ''
    assert (rows[1]['k'], rows[1]['settling_time'], rows[1]['lag.f1']) == ('1.0', '3.25', '0.5')


def test_the_best_trial_meets_every_constraint():
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction='minimize')
    for value, violation in ((1.0, 0.2), (2.0, -0.1), (3.0, 0.0)):
        trial = study.ask()
        trial.suggest_float('x', 0.0, 1.0)
        trial.set_user_attr('constraints', [violation])
        study.tell(trial, value)
    assert best_trial(study).value == 2.0  # 1.0 missed its constraint
    infeasible = optuna.create_study(direction='maximize')
    trial = infeasible.ask()
    trial.set_user_attr('constraints', [0.5])
    infeasible.tell(trial, 1.0)
    assert best_trial(infeasible) is None


# The real thing: cfc-sweep's runs on this machine and on a Dask cluster.

GRID = ('experiment: config/experiments/short.yaml\n'
        'vary:\n  cruise_speed: [1.5, 2.5]\n  formation.k: [0.5, 2.0]\n')
NOT_COMPARED = ('wall_time', 'host')


def read_results(folder):
    with open(os.path.join(folder, 'results.csv')) as handle:
        return [{k: v for k, v in row.items() if k not in NOT_COMPARED}
                for row in csv.DictReader(handle)]


def sweep_command(*arguments):
    """Return the command of scripts/cfc-sweep (the wrapper execs the main: its pid)."""
    return [os.path.join(TOP, 'scripts', 'cfc-sweep'), *map(str, arguments)]


def wait_for(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'waited {timeout} s for {what}'
        time.sleep(0.2)


def finished_runs(folder):
    """Return how many runs of a sweep folder ended normally so far."""
    try:
        with open(os.path.join(folder, 'sweep.json')) as handle:
            runs = json.load(handle)['runs']
    except (OSError, ValueError):
        return 0
    return sum(1 for run in runs.values() if run['status'] in ('completed', 'time limit'))


def foreground_signals():
    """In the child: SIGINT and SIGTERM as a shell's foreground command has them."""
    # A test worker may hold them blocked or ignored (left so by a library in process);
    # both are inherited across exec, and Python keeps an inherited SIG_IGN.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def signal_masks(pid):
    """Return the SigBlk and SigIgn lines of a process, for a failure's message."""
    try:
        with open(f'/proc/{pid}/status') as handle:
            return ''.join(line for line in handle if line.startswith(('SigBlk', 'SigIgn')))
    except OSError:
        return ''


@pytest.fixture(scope='module')
def local_sweep(tmp_path_factory):
    """
    Run a 4-run sweep on this machine, interrupt it after its first run, resume it.

    One run at a time until the interruption: three runs are left when the first ends,
    time enough (however loaded the machine, which slows them alike) to interrupt it.
    """
    top = tmp_path_factory.mktemp('sweep')
    write_experiment(top)
    spec = write_spec(top, GRID)
    folder = top / 'local'
    process = subprocess.Popen(sweep_command(spec, '--output', folder, '--jobs', '1'),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=foreground_signals)
    try:
        wait_for(lambda: finished_runs(folder) >= 1 or process.poll() is not None, 600,
                 'the first run')
        dispositions = signal_masks(process.pid)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    interrupted = (process.returncode, out, err + dispositions, finished_runs(folder))
    resumed = subprocess.run(sweep_command('--resume', folder, '--jobs', '2'),
                             capture_output=True, text=True, timeout=600)
    return top, spec, folder, interrupted, resumed


@pytest.mark.system
@pytest.mark.timeout(900)
def test_an_interrupted_sweep_resumes_and_leaves_every_run(local_sweep):
    top, spec, folder, (code, out, err, done), resumed = local_sweep
    assert code == 130, err
    assert 'cfc-sweep --resume' in err and 1 <= done < 4
    assert resumed.returncode == 0, resumed.stderr
    assert f'{4 - done} of 4 runs to do' in resumed.stdout
    rows = read_results(folder)
    assert [row['id'] for row in rows] == ['p1-s1', 'p2-s1', 'p3-s1', 'p4-s1']
    assert [(row['cruise_speed'], row['formation.k']) for row in rows] == [
        ('1.5', '0.5'), ('1.5', '2.0'), ('2.5', '0.5'), ('2.5', '2.0')]
    assert {row['status'] for row in rows} == {'completed'}
    # The leader drives the 20 m faster at the higher cruise speed, whatever the springs.
    done_at = {row['id']: float(row['leader_done_time']) for row in rows}
    assert max(done_at['p3-s1'], done_at['p4-s1']) < min(done_at['p1-s1'], done_at['p2-s1'])
    # Each run folder is a normal run; its experiment runs again as it is, to the same
    # metrics (the runs are deterministic).
    for row in rows:
        assert (folder / 'runs' / row['id'] / 'bag' / 'metadata.yaml').exists()
    again = subprocess.run([sys.executable, '-m', 'cfc_bringup.run_main',
                            folder / 'config' / 'experiments' / 'p2-s1.yaml', '--output',
                            top / 'again', '--no-progress'], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    assert json.loads((top / 'again' / 'metrics.json').read_text()) == json.loads(
        (folder / 'runs' / 'p2-s1' / 'metrics.json').read_text())
    names = sorted(os.listdir(folder / 'figures'))
    assert 'leader_done_time_vs_cruise_speed.png' not in names  # not a chosen metric
    assert 'free_length_error_rms_cruise_vs_formation.k.png' in names
    assert 'min_body_clearance_map.png' in names  # two keys on a grid
    state = json.loads((folder / 'sweep.json').read_text())
    assert [session['interrupted'] for session in state['sessions']] == [True, False]


@pytest.mark.system
def test_a_run_that_fails_is_recorded_with_its_reason(tmp_path):
    from cfc_bringup.execution import run_point
    write_experiment(tmp_path)
    spec = load_spec(write_spec(tmp_path, GRID))
    files = point_files(spec, spec.points[0])
    files['config/trajectories/short.yaml'] = 'name: short\n'  # no waypoints: refused
    result = run_point(files, 'p1-s1', None)
    assert (result.status, result.exit_code) == ('failed (exit 2)', 2)
    assert result.message.startswith('cfc-run: ') and 'short.yaml' in result.message
    assert result.metrics is None and result.archive is None


def start_cluster(folder):
    """Start a real dask scheduler and two workers on this machine; return their processes."""
    folder.mkdir()
    scheduler_file = folder / 'scheduler.json'
    logs = []

    def start(*arguments, name):
        log = open(folder / f'{name}.log', 'w')
        logs.append(log)
        return subprocess.Popen([os.path.join(VENV, 'dask'), *map(str, arguments)],
                                stdout=log, stderr=subprocess.STDOUT, cwd=folder)

    scheduler = start('scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                      '--scheduler-file', scheduler_file, name='scheduler')
    wait_for(scheduler_file.exists, 120, 'the scheduler')
    address = json.loads(scheduler_file.read_text())['address']
    workers = []
    for i in (1, 2):  # as a user starts them
        log = open(folder / f'worker{i}.log', 'w')
        logs.append(log)
        workers.append(subprocess.Popen(
            [os.path.join(TOP, 'scripts', 'cfc-worker'), address, '--no-nanny',
             '--no-dashboard', '--name', f'w{i}', '--local-directory', folder / f'w{i}'],
            stdout=log, stderr=subprocess.STDOUT, cwd=folder))
    wait_for(lambda: all((folder / f'worker{i}.log').read_text().count('Registered to')
                         for i in (1, 2)), 120, 'two workers')
    return address, scheduler, workers, logs


@pytest.mark.system
@pytest.mark.timeout(900)
def test_the_same_sweep_on_a_dask_cluster_gives_the_same_results_with_a_worker_killed(
        local_sweep):
    top, spec, local, _, _ = local_sweep
    address, scheduler, workers, logs = start_cluster(top / 'cluster')
    folder = top / 'dask'
    try:
        process = subprocess.Popen(sweep_command(spec, '--output', folder, '--scheduler',
                                                 address), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        # Kill one worker while the sweep goes: its run goes to the other worker.
        wait_for(lambda: (folder / 'sweep.json').exists() or process.poll() is not None,
                 300, 'the sweep to start')
        time.sleep(1.0)
        workers[0].kill()
        out, err = process.communicate(timeout=600)
        # The matrix on the same cluster (the one worker left): a short run of it.
        matrix = subprocess.run([sys.executable, '-m', 'cfc_bringup.matrix', '--short',
                                 '--only', 'wedge3_straight_undamped', '--scheduler',
                                 address, '--output', top / 'matrix'],
                                capture_output=True, text=True, timeout=600)
    finally:
        for child in (*workers, scheduler):
            if child.poll() is None:
                child.terminate()
        for child in (*workers, scheduler):
            try:
                child.wait(timeout=20)
            except subprocess.TimeoutExpired:
                child.kill()
        for log in logs:
            log.close()
    assert process.returncode == 0, err
    assert '4 of 4 runs finished' in out
    assert read_results(folder) == read_results(local)  # value for value
    hosts = {json.loads((folder / 'sweep.json').read_text())['runs'][r]['host']
             for r in ('p1-s1', 'p4-s1')}
    assert hosts == {socket.gethostname()}
    assert (folder / 'runs' / 'p4-s1' / 'bag' / 'metadata.yaml').exists()
    assert matrix.returncode == 0, matrix.stdout[-2000:] + matrix.stderr[-2000:]
    assert f'on the Dask scheduler {address}' in matrix.stdout
    run = top / 'matrix' / 'runs' / 'wedge3_straight_undamped'
    assert (top / 'matrix' / 'report.md').exists() and (run / 'bag' / 'metadata.yaml').exists()
    (entry,) = json.loads((top / 'matrix' / 'matrix.json').read_text())['runs']
    assert (entry['status'], entry['exit_code']) == ('time limit', 0)
    # every 10 ms step of its 4 s recorded (the run folder came back whole)
    assert json.loads((run / 'metrics.json').read_text())['messages_per_topic'][
        '/leader/odom'] == 401


@pytest.mark.system
@pytest.mark.timeout(900)
def test_a_tuning_study_finds_the_known_optimum_and_writes_a_runnable_best(tmp_path):
    # The leader's time to drive the path falls as its cruise speed rises: the best of
    # any set of trials is the one with the highest speed.
    write_experiment(tmp_path)
    spec = write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\n'
        'tune:\n  cruise_speed: {low: 1.0, high: 3.0}\n'
        'objective: {metric: leader_done_time, direction: minimize}\n'
        "constraints: ['min_body_clearance >= 0.5']\n"
        'trials: 2\nparallel: 2\nsampler: random\nseed: 3\n'))
    folder = tmp_path / 'study'
    result = subprocess.run([os.path.join(TOP, 'scripts', 'cfc-tune'), spec, '--output',
                             folder, '--jobs', '2'], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    with open(folder / 'trials.csv') as handle:
        trials = list(csv.DictReader(handle))
    assert [t['state'] for t in trials] == ['COMPLETE'] * 2
    assert {t['feasible'] for t in trials} == {'True'}
    fastest = max(trials, key=lambda t: float(t['cruise_speed']))
    assert [t['best'] for t in trials].count('True') == 1 and fastest['best'] == 'True'
    assert float(fastest['leader_done_time']) == min(float(t['leader_done_time'])
                                                     for t in trials)
    # The best experiment runs as it is and gives the best trial's value again.
    best = folder / 'best' / 'config' / 'experiments' / 'best.yaml'
    assert load_experiment(str(best)).cruise_speed == float(fastest['cruise_speed'])
    again = subprocess.run([sys.executable, '-m', 'cfc_bringup.run_main', best, '--output',
                            tmp_path / 'again', '--no-progress'], capture_output=True,
                           text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    metrics = json.loads((tmp_path / 'again' / 'metrics.json').read_text())
    assert metrics['leader_done_time'] == float(fastest['leader_done_time'])
    assert (folder / 'figures' / 'optimisation_history.png').exists()
    assert len(read_results(folder)) == 2  # the trials as a sweep's runs


@pytest.mark.system
@pytest.mark.timeout(900)
def test_an_interrupted_study_resumes_to_its_number_of_trials_with_new_values(tmp_path):
    """
    Ctrl-C after the first trial's run, then ``--resume``: all the trials asked for, new values.

    The study ends with as many trials whose runs ended as it asked for, each at values of
    its own. A trial whose run the Ctrl-C stopped is listed as INTERRUPTED and not counted; the
    resumed sampler goes on from the trials it holds rather than drawing the first
    session's values again.
    """
    write_experiment(tmp_path)
    spec = write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\n'
        'tune:\n  cruise_speed: {low: 1.0, high: 3.0}\n'
        'objective: {metric: leader_done_time, direction: minimize}\n'
        'trials: 3\nparallel: 1\nsampler: random\nseed: 3\n'))
    folder = tmp_path / 'study'
    tune = os.path.join(TOP, 'scripts', 'cfc-tune')
    process = subprocess.Popen([tune, spec, '--output', folder, '--jobs', '1'],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=foreground_signals)
    try:
        wait_for(lambda: finished_runs(folder) >= 1 or process.poll() is not None, 600,
                 'the first trial')
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, err
    assert 'cfc-tune --resume' in err
    resumed = subprocess.run([tune, '--resume', folder, '--jobs', '1'], capture_output=True,
                             text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    with open(folder / 'trials.csv') as handle:
        trials = list(csv.DictReader(handle))
    ran = [t for t in trials if t['state'] == 'COMPLETE']
    assert len(ran) == 3 and {t['state'] for t in trials} <= {'COMPLETE', 'INTERRUPTED'}
    assert len({t['cruise_speed'] for t in ran}) == 3  # none drawn again
    assert sorted(row['id'] for row in read_results(folder)
                  if row['status'] == 'completed') == sorted(t['run'] for t in ran)


def test_a_points_experiment_has_no_live_view_of_the_base_experiments(tmp_path):
    write_experiment(tmp_path, foxglove=8765, foxglove_pace='real')
    spec = load_spec(write_spec(tmp_path, (
        'experiment: config/experiments/short.yaml\nvary:\n  cruise_speed: [1.5, 2.0]\n')))
    assert load_experiment(spec.experiment_file).foxglove == 8765
    for point in spec.points:
        experiment = load_experiment(write_files(point_files(spec, point),
                                                 str(tmp_path / point.id)))
        assert (experiment.foxglove, experiment.foxglove_pace) == (None, 'sim')


def test_the_shipped_sweep_specs_load_with_their_points():
    folder = os.path.join(CONFIG, 'sweeps')
    for name in sorted(os.listdir(folder)):
        spec = load_spec(os.path.join(folder, name))
        assert spec.points and spec.engine == 'direct', name
    spec = load_spec(os.path.join(folder, 'racetrack_settling.yaml'))
    assert len(spec.points) == 3 * 3 * 2
    assert {p.values['formation.scale'] for p in spec.points} == {0.6, 1.0, 1.5}
