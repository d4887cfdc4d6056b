"""
The experiment matrix (scripts/cfc-matrix) and its report.

The claim measures and checks are tested on synthetic runs in test_claims.py. The
short matrix is run here for real, through the command a user runs: ``cfc-matrix
--short`` does one run of each kind (`cfc_bringup.matrix.SHORT_RUNS`: the 3-robot wedge on
the straight line without damping, the 3-robot vee on the racetrack with damping, the
5-robot wedge on the racetrack without damping, the 5-robot vee on the straight line
with damping, preliminary tests 1 (no torsional springs, no dampers) and 7 (both), and
the 5-robot vee with the wedge's constants on the racetrack), a few simulated seconds
each, two side by side. Each run claims a ROS domain of its own and keeps discovery on
this machine (the runner does both).
"""

import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time

from cfc_analysis import report
from cfc_bringup import experiment, matrix
from cfc_bringup.experiment import load_experiment
from cfc_core.obstacles import RepulsionParameters
from helpers.cli import call_main
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MATRIX = os.path.join(TOP, 'scripts', 'cfc-matrix')
FORMATIONS = os.path.join(TOP, 'config', 'formations')


# -- the matrix ------------------------------------------------------------------------

def test_the_matrix_is_the_seeds_sixteen_runs_eight_tests_the_vee_controls_and_beyond():
    runs = matrix.matrix_runs(1)
    assert len({run.name for run in runs}) == len(runs) == 16 + 8 + 4 + 4 + 7
    beyond = [r for r in runs if r.kind == 'beyond']
    assert [r.name for r in beyond] == list(matrix.BEYOND_RUNS)
    main = {(r.trajectory, r.shape, r.robots, r.damping) for r in runs if r.kind == 'main'}
    assert len(main) == 16
    assert {r.formation for r in runs if r.kind == 'preliminary'} == {
        f'prelim{i}' for i in range(1, 9)}
    # The torsion pairs (tests 2 -> 3, 6 -> 7) again on the straight line.
    assert {(r.name, r.formation, r.trajectory) for r in runs if r.kind == 'torsion'} == {
        (f'prelim{i}_straight', f'prelim{i}', 'straight') for i in (2, 3, 6, 7)}
    for run in runs:
        assert os.path.isfile(os.path.join(FORMATIONS, f'{run.formation}.yaml'))


def test_the_short_matrix_has_one_run_of_each_kind():
    runs = matrix.select_runs(matrix.matrix_runs(), short=True)
    assert {r.name for r in runs} == set(matrix.SHORT_RUNS)
    for attribute in ('kind', 'trajectory', 'shape', 'robots', 'damping'):
        every = {getattr(r, attribute) for r in matrix.matrix_runs()}
        assert {getattr(r, attribute) for r in runs} == every, attribute


def test_every_run_is_repeated_with_other_initial_errors(tmp_path):
    runs = matrix.matrix_runs()
    # the seed's runs with every seed; the runs beyond the seed once (no claim compares them)
    assert len(runs) == 32 * matrix.SEEDS + len(matrix.BEYOND_RUNS)
    first = {run.name: run for run in runs if run.seed == 1}
    for run in runs:
        assert run.base in first
        assert run.name == (run.base if run.seed == 1 else f'{run.base}_seed{run.seed}')
    chosen = [run for run in runs if run.base == 'vee5_racetrack_damped']
    paths = matrix.write_experiments(chosen, str(tmp_path))
    starts = [load_experiment(paths[run.name]).initial_errors for run in chosen]
    assert len({tuple(sorted(errors.items())) for errors in starts}) == matrix.SEEDS
    for errors in starts:  # the same distance from their places, other directions
        for dx, dy in errors.values():
            assert math.hypot(dx, dy) == pytest.approx(experiment.DEFAULT_ERROR, abs=2e-3)


def test_a_beyond_run_takes_its_experiments_obstacles_and_changes(tmp_path):
    runs = {run.name: run for run in matrix.matrix_runs(1) if run.kind == 'beyond'}
    paths = matrix.write_experiments(list(runs.values()), str(tmp_path), short=True)
    for name, path in paths.items():
        written = load_experiment(path)
        source = load_experiment(os.path.join(matrix.CONFIG, 'experiments', f'{name}.yaml'))
        assert written.timed_obstacles == source.timed_obstacles
        assert [c.resolved() for c in written.changes] == [
            c.resolved() for c in source.changes]
        assert (written.faults, written.pacing) == (source.faults, source.pacing)
        assert written.time_limit == matrix.SHORT_BEYOND_TIME


def test_generated_experiments_validate_and_carry_the_clock(tmp_path):
    runs = matrix.matrix_runs(1)
    paths = matrix.write_experiments(runs, str(tmp_path), short=False, clock=None)
    for run in runs:
        loaded = load_experiment(paths[run.name])
        assert loaded.formation.name == run.formation and loaded.damping == run.damping
        assert loaded.time_limit == matrix.TIME_LIMITS[run.trajectory]
    if 'clock' in experiment._KEYS:
        short = matrix.write_experiments(runs[:1], str(tmp_path / 's'), True, 'lockstep')
        assert 'clock: lockstep' in open(short[runs[0].name]).read()
        assert load_experiment(short[runs[0].name]).time_limit == matrix.SHORT_TIME


def test_direct_engine_experiments_name_the_engine_and_no_clock(tmp_path):
    runs = matrix.matrix_runs()[:2]
    paths = matrix.write_experiments(runs, str(tmp_path), True, 'lockstep', 'direct')
    for run in runs:
        text = open(paths[run.name]).read()
        assert 'engine: direct' in text and 'clock:' not in text
        loaded = load_experiment(paths[run.name])
        assert (loaded.engine, loaded.clock, loaded.layout) == ('direct', 'lockstep', None)


def test_a_schema_without_the_clock_key_falls_back_to_real_time(monkeypatch):
    monkeypatch.setattr(experiment, '_KEYS', experiment._KEYS - {'clock'})
    clock, note = matrix.supported_clock('lockstep')
    assert clock is None and 'real time' in note
    assert matrix.supported_clock('realtime') == (None, None)


@pytest.mark.parametrize('args, message', [
    (['--jobs', '0'], '--jobs must be >= 1'),
    (['--seeds', '0'], '--seeds must be >= 1'),
    (['--safety-margin', '-1'], '--safety-margin must be a finite number >= 0, not -1.0'),
    (['--only', 'nosuchrun'], 'no run of the matrix matches'),
    (['--clock', 'sundial'], 'invalid choice'),
    (['--engine', 'warp'], 'invalid choice'),
    (['--clock', 'realtime'], 'the direct engine runs in lockstep only')])
def test_bad_input_is_one_line_and_exit_code_2(args, message):
    code, _, err = call_main(matrix.main, 'cfc-matrix', *args)
    assert code == 2
    assert message in err and 'Traceback' not in err
    lines = err.strip().splitlines()
    if 'invalid choice' in message:  # argparse's refusal: the usage, then its one line
        assert lines[0].startswith('usage: cfc-matrix') and len(lines) >= 2, lines
        assert message in lines[-1], lines
    else:
        assert len(lines) == 1, lines


def test_an_existing_folder_that_is_not_a_matrix_is_never_replaced(tmp_path):
    (tmp_path / 'precious.txt').write_text('keep me')
    code, _, err = call_main(matrix.main, 'cfc-matrix', '--short', '--output', tmp_path,
                             '--overwrite')
    assert code == 2 and 'not a matrix folder' in err
    assert len(err.strip().splitlines()) == 1, err
    assert (tmp_path / 'precious.txt').read_text() == 'keep me'


# -- the short matrix, for real ----------------------------------------------------------

@pytest.mark.system
@pytest.mark.timeout(400)
def test_short_matrix_runs_every_kind_and_reports(tmp_path):
    folder = tmp_path / 'matrix'
    done = subprocess.run([MATRIX, '--short', '--animations', '--output', str(folder)],
                          capture_output=True, text=True, timeout=380)
    print(done.stdout[-2000:], done.stderr[-1000:])
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert re.search(r'wall time [0-9.]+ s', done.stdout)
    assert not (folder / '.handoff').exists()  # what the runs left for the report: gone
    record = json.loads((folder / 'matrix.json').read_text())
    assert record['engine'] == 'direct'
    assert sorted(run['name'] for run in record['runs']) == sorted(matrix.SHORT_RUNS)
    for run in record['runs']:
        assert run['status'] in ('completed', 'time limit'), run
        assert (folder / run['folder'] / 'bag' / 'metadata.yaml').is_file()
    text = (folder / 'report.md').read_text()
    figures = re.findall(r'!\[[^\]]*\]\((figures/[^)]+)\)', text)
    assert len(figures) >= len(matrix.SHORT_RUNS)
    for figure in figures:
        assert (folder / figure).stat().st_size > 1000, figure
    for title in ("No two vehicles' bodies closer than 0.5 m in any run",
                  'Every run recorded finite energies', 'Evidence: every run recorded its '
                  'poses at >= 90 Hz, no gap over 0.1 s'):
        assert f'| {title} | **PASS** |' in text
    for run in matrix.SHORT_RUNS:
        assert f'| {run} |' in text  # in the metrics table
    assert 'settled at the first instant' in text  # the settling rule is written out
    # The runs beyond the seed: their own section, new results, with their figures;
    # the gate's followers passed it (45 s) without touching a post.
    beyond = text.split('## Beyond the seed: obstacles and formation change')[1].split('## ')[0]
    assert 'New results, not claims of the seed' in beyond
    short_beyond = [run.name for run in matrix.select_runs(matrix.matrix_runs(1), short=True)
                    if run.kind == 'beyond']
    for name in short_beyond:
        assert f'| {name} |' in beyond
        assert f'(figures/beyond_positions_{name}.png)' in text
    # The lag table: through the gate a follower fell behind its place (the posts hold
    # it back), as the run's metrics say; the leader neither paced (off) nor yielded (no
    # obstacle on its path); the change's run has no lag ('-').
    lag = [line.split(' | ') for line in beyond.splitlines()
           if line.startswith('| gate_straight |')][-1]
    lags = json.loads((folder / 'runs' / 'gate_straight' / 'metrics.json').read_text())[
        'follower_max_lag']
    worst = max(lags, key=lambda name: lags[name]['lag'])
    assert lags[worst]['lag'] > 0.0
    assert lag[1:3] == [f'{lags[worst]["lag"]:.2f}', f'{worst}, {lags[worst]["time"]:.1f}']
    assert lag[3:5] == ['0.0', '0.0']
    assert [line for line in beyond.splitlines()
            if line.startswith('| wedge_to_vee_straight | - | - |')]
    gate = next(line for line in beyond.splitlines() if line.startswith('| gate_straight |'))
    # The least clearance to a post [m]: a follower's, within the repulsion's 3 m range
    # (the leader passes 2.1 m off the posts), never down to its cap d_min = 0.1 m.
    assert RepulsionParameters().min_clearance < float(gate.split(' | ')[2]) < 2.1
    assert '| wedge_to_vee_straight | to vee3 | 25.0-35.0 |' in beyond
    for run in matrix.select_runs(matrix.matrix_runs(1), short=True):
        if run.kind == 'main':  # one animation per main run, linked
            assert f'(figures/animation_{run.name}.gif)' in text
            assert (folder / 'figures' / f'animation_{run.name}.gif').stat().st_size > 1000

    # The report took each run's metrics from its metrics.json: with none of them (and
    # one run's in another's folder, which is not its bag's; one written by an older
    # analysis, which says otherwise) it computes them from the bags, and says the same,
    # figure for figure.
    drawn = {figure: (folder / figure).read_bytes() for figure in figures}
    runs = folder / 'runs'
    shutil.copy(runs / 'gate_straight' / 'metrics.json', runs / 'prelim1' / 'kept.json')
    older = json.loads((runs / 'prelim7' / 'metrics.json').read_text())
    older.update(metrics_version=older['metrics_version'] - 1, min_body_clearance=0.01)
    for written in runs.glob('*/metrics.json'):
        written.unlink()
    (runs / 'prelim1' / 'kept.json').rename(runs / 'prelim1' / 'metrics.json')
    (runs / 'prelim7' / 'metrics.json').write_text(json.dumps(older))
    done = subprocess.run([sys.executable, '-m', 'cfc_analysis.report', str(folder)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    again = (folder / 'report.md').read_text()  # (without the animations' section)
    # (the matrix's whole time, which matrix.json has once the matrix has ended)
    whole = re.compile(r'; the whole command, this report included, [0-9.]+ s')
    assert whole.sub('', again.split('Animations of the runs:')[0]) == \
        whole.sub('', text.split('## Animations')[0])
    assert again.split('## Metrics of every run')[1] == text.split('## Metrics of every run')[1]
    assert {figure: (folder / figure).read_bytes() for figure in figures} == drawn

    # A bag gone and a bag corrupted: the report is still written, the claims that need
    # those runs are INCOMPLETE and name them.
    gone, corrupt = 'prelim1', 'vee3_racetrack_damped'
    shutil.rmtree(folder / 'runs' / gone / 'bag')
    for mcap in (folder / 'runs' / corrupt / 'bag').glob('*.mcap'):
        mcap.write_bytes(b'\x89MCAP0\r\n' + b'\0' * 64)
    done = subprocess.run([sys.executable, '-m', 'cfc_analysis.report', str(folder)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    text = (folder / 'report.md').read_text()
    assert "| No two vehicles' bodies closer than 0.5 m in any run | **INCOMPLETE** |" in text
    assert f'{gone} (no complete bag: runs/{gone}/bag)' in text
    assert f'{corrupt} (bag unreadable: runs/{corrupt}/bag' in text
    assert f'used {len(matrix.SHORT_RUNS) - 2} of {len(matrix.SHORT_RUNS)} runs' in text
    # Written again without --animations: none drawn or linked, the way to draw them said.
    assert '(figures/animation_' not in text and '--animations' in text


def test_the_report_of_a_folder_that_is_not_a_matrix_is_refused_in_one_line(tmp_path):
    for setup in (lambda: None, lambda: (tmp_path / 'matrix.json').write_text('[1, 2]')):
        setup()
        code, _, err = call_main(report.main, 'python -m cfc_analysis.report', tmp_path)
        assert code == 2
        assert 'not a matrix folder' in err and 'Traceback' not in err
        assert len(err.strip().splitlines()) == 1


def test_the_progress_table_is_redrawn_in_place_on_a_terminal(tmp_path):
    runs = matrix.select_runs(matrix.matrix_runs(), ['prelim1', 'prelim2'])
    jobs = [matrix.Job(run, 'unused.yaml', str(tmp_path)) for run in runs]
    (tmp_path / 'logs').mkdir()
    jobs[0].status, jobs[0].started = 'running', 0.0
    (tmp_path / 'logs' / 'prelim1.log').write_text(
        'prelim1: t   11.1 s  leader   6.4 %  potential energy   3.4108 J\n')
    jobs[0]._read_progress()
    stream = io.StringIO()
    display = matrix.Display(jobs, stream, tty=True)
    display.refresh(force=True)
    display.refresh(force=True)
    text = stream.getvalue()
    rows = len(jobs) + 2
    assert text.count(f'\x1b[{rows}F') == 1  # the second drawing overwrites the first
    first = text.split(f'\x1b[{rows}F')[0]
    assert 'prelim1' in first and '11.1' in first and '6 %' in first
    assert re.search(r'prelim2 +preliminary +pending', first)


def test_resume_keeps_the_runs_that_ended_and_sets_the_others_aside(tmp_path):
    done, failed, never = matrix.select_runs(matrix.matrix_runs(),
                                             ['prelim1', 'prelim2', 'prelim3'])
    entries = []
    for run, status, code in ((done, 'completed', 0), (failed, 'failed', 1),
                              (never, 'not started', None)):
        job = matrix.Job(run, 'unused.yaml', str(tmp_path))
        job.status, job.exit_code = status, code
        entries.append(job.record())
    (tmp_path / 'logs').mkdir()
    for run in (done, failed):
        (tmp_path / 'runs' / run.name).mkdir(parents=True)
        (tmp_path / 'logs' / f'{run.name}.log').write_text('log')
    (tmp_path / 'runs' / failed.name / 'run.json').write_text(json.dumps(
        {'status': 'failed', 'message': 'lockstep stalled'}))
    jobs = [matrix.Job.restored(run, entry, str(tmp_path))
            for run, entry in zip((done, failed, never), entries)]
    assert jobs[0].ended is not None and jobs[0].ok
    assert jobs[1].ended is None and jobs[1].attempt == 2
    assert jobs[1].failed_attempts[0]['message'] == 'lockstep stalled'
    assert (tmp_path / 'runs' / f'{failed.name}.attempt1' / 'run.json').is_file()
    assert not (tmp_path / 'runs' / failed.name).exists()
    assert (tmp_path / 'logs' / f'{failed.name}.attempt1.log').is_file()
    assert jobs[2].ended is None and jobs[2].attempt == 1 and not jobs[2].failed_attempts
    # A failed attempt's decoded bag, left for the report, goes with it: not the run's.
    handoff = tmp_path / '.handoff'
    handoff.mkdir()
    (tmp_path / 'runs' / failed.name).mkdir()
    (handoff / f'{failed.name}.pickle').write_bytes(b'attempt 2')
    (handoff / f'{done.name}.pickle').write_bytes(b'kept')
    jobs[1].handoff = handoff
    jobs[1].keep_failed_attempt()
    assert sorted(path.name for path in handoff.iterdir()) == [f'{done.name}.pickle']


@pytest.mark.system
def test_a_forked_run_is_the_run_and_stops_on_sigint_with_its_bag(tmp_path):
    """`cfc_bringup.forked`: what the matrix starts on the direct engine."""
    from cfc_bag.bag import check_bag
    from cfc_bringup.forked import ForkedRun, preload
    from test_system import experiment_file
    preload()
    path = experiment_file(tmp_path, time_limit=3000, engine='direct',
                           trajectory=os.path.join(TOP, 'config', 'trajectories',
                                                   'racetrack.yaml'))
    log = tmp_path / 'run.log'
    run = ForkedRun(['cfc-run', path, '--no-progress'], str(log), dict(os.environ))
    # Interrupted once it has written to its bag (not at a fixed wall time: the run
    # steps at 40x real time and more).
    bag = tmp_path / 'run' / 'bag' / 'bag_0.mcap'
    deadline = time.monotonic() + 120
    while not (bag.exists() and bag.stat().st_size > 100_000):
        assert run.poll() is None and time.monotonic() < deadline, \
            log.read_text() if log.exists() else ''
        time.sleep(0.02)
    run.send_signal(signal.SIGINT)
    assert run.wait() == 130, log.read_text()
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert record['status'] == 'interrupted' and record['exit_code'] == 130
    assert check_bag(str(tmp_path / 'run' / 'bag')).counts['/clock'] > 1
    # Bad input: the run's own refusal, its exit code, into the log.
    refused = ForkedRun(['cfc-run', str(tmp_path / 'missing.yaml')], str(log),
                        dict(os.environ))
    assert refused.wait() == 2
    assert log.read_text().startswith('cfc-run: ') and len(log.read_text().splitlines()) == 1
