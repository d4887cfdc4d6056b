"""
The experiment matrix (scripts/cfc-matrix) and its report.

The claim measures and checks are tested on synthetic runs with known answers. The
short matrix is then run for real, through the command a user runs: ``cfc-matrix
--short`` does one run of each kind (`cfc_bringup.matrix.SHORT_RUNS`: the 3-robot wedge on
the straight line without damping, the 3-robot vee on the racetrack with damping, the
5-robot wedge on the racetrack without damping, the 5-robot vee on the straight line
with damping, preliminary tests 1 (no torsional springs, no dampers) and 7 (both), and
the 5-robot vee with the wedge's constants on the racetrack), a few simulated seconds
each, two side by side. Each run claims a ROS domain of its own and keeps discovery on
this machine (the runner does both).
"""

from dataclasses import replace
import io
import json
import math
import os
import re
import subprocess

from cfc_bringup import experiment, matrix, report
from cfc_bringup.analysis import (claim_metrics, orientation_drift, orientation_errors,
                                  potential_energy_oscillation, RunData)
from cfc_bringup.experiment import load_experiment
from cfc_core.formation import load_formation
import numpy as np
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MATRIX = os.path.join(TOP, 'scripts', 'cfc-matrix')
FORMATIONS = os.path.join(TOP, 'config', 'formations')


def formation(name):
    return load_formation(os.path.join(FORMATIONS, f'{name}.yaml'))


def synthetic_run(shape, rotation_rate=0.0, leader_turn_rate=0.0, energy=None,
                  duration=60.0, rate=100.0):
    """
    Return a RunData of a leader driving at 2 m/s and followers on its formation's places.

    The followers' places turn with the leader's heading (``leader_turn_rate`` [rad/s])
    and, on top of that, rotate about the leader at ``rotation_rate`` [rad/s].
    ``energy`` is a function of time giving the potential energy [J].
    """
    t = np.arange(0.0, duration, 1.0 / rate)
    heading = leader_turn_rate * t
    leader_xy = np.column_stack([np.cumsum(2.0 * np.cos(heading)) / rate,
                                 np.cumsum(2.0 * np.sin(heading)) / rate])
    poses = {shape.leader: np.column_stack([t, leader_xy, heading])}
    for name in shape.followers:
        x, y = shape.positions[name]
        turn = heading + rotation_rate * t
        poses[name] = np.column_stack([
            t, leader_xy[:, 0] + np.cos(turn) * x - np.sin(turn) * y,
            leader_xy[:, 1] + np.sin(turn) * x + np.cos(turn) * y, heading])
    energy = energy or (lambda time: 0.0 * time)
    potential = np.asarray(energy(t), dtype=float)
    return RunData(poses=poses, energy_t=t, potential_energy=potential,
                   torsional_energy=np.zeros_like(t), edge_names=['f1-leader'],
                   free_length_errors=np.sqrt(2.0 * potential)[:, None],
                   leader=shape.leader, start_time=0.0)


def result(name, data, model, **entry):
    values = {'name': name, 'kind': 'main', 'status': 'completed', 'trajectory': 'straight',
              'damping': False, 'shape': 'wedge', 'robots': 3, 'test': None,
              'wall_time': 1.0, 'simulated_time': 1.0}
    values.update(entry)
    return report.RunResult(values, data, model, claim_metrics(data, 30.0, model))


# -- the measures ----------------------------------------------------------------------

@pytest.mark.parametrize('turn_rate', [0.0, 0.2])
def test_a_shape_that_keeps_its_places_has_no_orientation_error(turn_rate):
    shape = formation('wedge3')
    t, angles = orientation_errors(synthetic_run(shape, leader_turn_rate=turn_rate), shape)
    assert t.size > 100
    np.testing.assert_allclose(angles, 0.0, atol=1e-9)


def test_a_rotating_shape_has_a_growing_orientation_error_past_half_a_turn():
    shape = formation('wedge5')
    rate = math.radians(6.0)  # 360 deg in 60 s
    t, angles = orientation_errors(synthetic_run(shape, rotation_rate=rate), shape)
    np.testing.assert_allclose(angles, rate * t, atol=1e-6)
    assert angles[-1] > 1.9 * math.pi  # unwrapped: it keeps growing past pi
    assert orientation_drift(t, angles) == pytest.approx(rate * 40.0, rel=0.01)


def test_without_the_formation_file_the_start_shape_is_the_reference():
    shape = formation('vee3')
    data = synthetic_run(shape, rotation_rate=0.05, leader_turn_rate=0.1)
    t, with_file = orientation_errors(data, shape)
    _, from_start = orientation_errors(data)
    np.testing.assert_allclose(from_start, with_file, atol=1e-6)


def test_energy_oscillation_is_the_standard_deviation_after_settling():
    shape = formation('wedge3')
    constant = synthetic_run(shape, energy=lambda t: np.where(t < 30.0, 5.0, 0.2))
    assert potential_energy_oscillation(constant, 30.0) == pytest.approx(0.0, abs=1e-12)
    swinging = synthetic_run(shape, energy=lambda t: 1.0 + 0.5 * np.sin(2.0 * np.pi * t / 5.0))
    assert potential_energy_oscillation(swinging, 30.0) == pytest.approx(
        0.5 / math.sqrt(2.0), rel=0.01)


# -- the claims ------------------------------------------------------------------------

@pytest.mark.parametrize('settled, verdict', [(0.05, report.PASS), (0.5, report.FAIL)])
def test_settled_energy_claim_holds_only_when_the_settled_energy_is_small(settled, verdict):
    shape = formation('wedge3')
    # A peak of 10 J in the first seconds, then a constant: 0.5 % or 5 % of the peak.
    data = synthetic_run(shape, energy=lambda t: np.where(t < 5.0, 10.0 * t / 5.0,
                                                          np.where(t < 30.0, 1.0, settled)))
    claim = report.claim_settled_energy([result('wedge3_straight_undamped', data, shape)])
    assert claim.verdict == verdict, claim.summary
    assert f'{100 * settled / np.max(data.potential_energy):.2f} %' in claim.summary


def test_the_leaders_final_stop_is_not_part_of_the_settled_cruise():
    shape = formation('wedge3')
    data = synthetic_run(shape, energy=lambda t: np.where(
        t < 5.0, 10.0, np.where(t < 52.0, 0.01, 5.0)))
    # The leader brakes from 2 m/s to rest over its last 10 s; the energy rises after.
    leader = data.poses['leader']
    t = leader[:, 0]
    speed = np.where(t < 50.0, 2.0, 2.0 * (60.0 - t) / 10.0)
    leader[:, 1] = np.concatenate([[0.0], np.cumsum(speed[1:] * np.diff(t))])
    metrics = claim_metrics(data, 30.0, shape)
    assert metrics['braking_time'] == pytest.approx(50.0, abs=1.0)
    assert metrics['potential_energy_cruise_fraction'] == pytest.approx(0.001, rel=0.01)
    assert metrics['potential_energy_settled_fraction'] > 0.1
    claim = report.claim_settled_energy([result('wedge3_straight_damped', data, shape)])
    assert claim.verdict == report.PASS, claim.summary


@pytest.mark.parametrize('free_rate, held_rate, verdict', [
    (math.radians(3.0), 0.0, report.PASS),     # k_t = 0 turns 180 deg, k_t > 0 holds
    (0.0, 0.0, report.FAIL),                   # k_t = 0 does not turn: no rotation seen
    (math.radians(3.0), math.radians(3.0), report.FAIL)])  # k_t > 0 turns too
def test_torsion_claim_compares_rotating_and_held_shapes(free_rate, held_rate, verdict):
    runs = []
    for test, rate in ((1, free_rate), (3, held_rate)):
        shape = formation(f'prelim{test}')
        runs.append(result(f'prelim{test}', synthetic_run(shape, rotation_rate=rate), shape,
                           kind='preliminary', test=test, trajectory='racetrack'))
    claim = report.claim_torsion(runs)
    assert claim.verdict == verdict, claim.summary


@pytest.mark.parametrize('damped_amplitude, verdict', [(0.1, report.PASS),
                                                       (0.8, report.FAIL)])
def test_damping_claim_pairs_runs_alike_but_for_their_dampers(damped_amplitude, verdict):
    shape = formation('wedge3')

    def swinging(amplitude):
        return synthetic_run(shape, energy=lambda t: 1.0 + amplitude * np.sin(t))

    runs = [result('wedge3_straight_undamped', swinging(0.5), shape),
            result('wedge3_straight_damped', swinging(damped_amplitude), shape, damping=True),
            # Other springs: not a pair of either.
            result('vee3_straight_damped', swinging(0.9), formation('vee3'), damping=True,
                   shape='vee')]
    pairs = report.damping_pairs(runs)
    assert [(a.name, b.name) for a, b in pairs] == [('wedge3_straight_undamped',
                                                     'wedge3_straight_damped')]
    claim = report.claim_damping(runs)
    assert claim.verdict == verdict, claim.summary


def test_vee_constants_claim_compares_free_length_errors():
    own, weak = formation('vee3'), formation('vee3_wedge_constants')
    settings = {'damping': True, 'shape': 'vee', 'trajectory': 'racetrack'}
    runs = [result('vee3_racetrack_damped', synthetic_run(
                own, energy=lambda t: 0.01 + 0.0 * t), own, **settings),
            result('vee3_wedge_constants_racetrack', synthetic_run(
                weak, energy=lambda t: 0.5 + 0.0 * t), weak, kind='constants', **settings)]
    assert report.claim_vee_constants(runs).verdict == report.PASS
    runs[0], runs[1] = (replace(runs[0], metrics=dict(runs[0].metrics)),
                        replace(runs[1], metrics=dict(runs[1].metrics)))
    runs[1].metrics['free_length_error_rms_after_settling'] = 0.0
    assert report.claim_vee_constants(runs).verdict == report.FAIL


def test_separation_claim_fails_when_two_vehicles_come_within_a_metre():
    shape = formation('wedge3')
    near = synthetic_run(shape)
    near.poses['f2'] = near.poses['f1'].copy()
    near.poses['f2'][:, 2] += 0.5
    runs = [result('far', synthetic_run(shape), shape), result('near', near, shape)]
    claim = report.claim_separation(runs)
    assert claim.verdict == report.FAIL and 'near' in claim.summary
    assert report.claim_separation(runs[:1]).verdict == report.PASS


def test_short_mode_checks_only_what_a_few_seconds_show():
    shape = formation('wedge3')
    runs = [result('wedge3_straight_undamped', synthetic_run(shape), shape)]
    verdicts = [claim.verdict for claim in report.check_claims(runs, short=True)]
    assert verdicts == [report.NOT_CHECKED] * 4 + [report.PASS] * 3


def test_recording_check_fails_on_a_run_recorded_below_its_rate_or_with_gaps():
    shape = formation('wedge3')
    runs = [result('full', synthetic_run(shape, rate=100.0), shape)]
    assert report.claim_recording(runs).verdict == report.PASS
    slow = synthetic_run(shape, rate=40.0)
    gappy = synthetic_run(shape, rate=100.0)
    gappy.poses['f2'] = np.delete(gappy.poses['f2'], slice(1000, 1050), axis=0)  # 0.5 s
    for name, data in (('slow', slow), ('gappy', gappy)):
        claim = report.claim_recording(runs + [result(name, data, shape)])
        assert claim.verdict == report.FAIL and name in claim.summary, claim.summary


# -- the matrix ------------------------------------------------------------------------

def test_the_matrix_is_the_seeds_sixteen_runs_eight_tests_and_the_vee_controls():
    runs = matrix.matrix_runs()
    assert len({run.name for run in runs}) == len(runs) == 16 + 8 + 4
    main = {(r.trajectory, r.shape, r.robots, r.damping) for r in runs if r.kind == 'main'}
    assert len(main) == 16
    assert {r.formation for r in runs if r.kind == 'preliminary'} == {
        f'prelim{i}' for i in range(1, 9)}
    for run in runs:
        assert os.path.isfile(os.path.join(FORMATIONS, f'{run.formation}.yaml'))


def test_the_short_matrix_has_one_run_of_each_kind():
    runs = matrix.select_runs(matrix.matrix_runs(), short=True)
    assert {r.name for r in runs} == set(matrix.SHORT_RUNS)
    for attribute in ('kind', 'trajectory', 'shape', 'robots', 'damping'):
        every = {getattr(r, attribute) for r in matrix.matrix_runs()}
        assert {getattr(r, attribute) for r in runs} == every, attribute


def test_generated_experiments_validate_and_carry_the_clock(tmp_path):
    runs = matrix.matrix_runs()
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
    (['--only', 'nosuchrun'], 'no run of the matrix matches'),
    (['--clock', 'sundial'], 'invalid choice'),
    (['--engine', 'warp'], 'invalid choice'),
    (['--clock', 'realtime'], 'the direct engine runs in lockstep only')])
def test_bad_input_is_one_line_and_exit_code_2(args, message):
    done = subprocess.run([MATRIX, *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert message in done.stderr and 'Traceback' not in done.stderr


def test_an_existing_folder_that_is_not_a_matrix_is_never_replaced(tmp_path):
    (tmp_path / 'precious.txt').write_text('keep me')
    done = subprocess.run([MATRIX, '--short', '--output', str(tmp_path), '--overwrite'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and 'not a matrix folder' in done.stderr
    assert (tmp_path / 'precious.txt').read_text() == 'keep me'


# -- the short matrix, for real ----------------------------------------------------------

@pytest.mark.timeout(400)
def test_short_matrix_runs_every_kind_and_reports(tmp_path):
    folder = tmp_path / 'matrix'
    done = subprocess.run([MATRIX, '--short', '--output', str(folder)], capture_output=True,
                          text=True, timeout=380)
    print(done.stdout[-2000:], done.stderr[-1000:])
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert re.search(r'wall time [0-9.]+ s', done.stdout)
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
    for title in ('No two vehicles closer than 1 m in any run',
                  'Every run recorded finite energies', 'Evidence: every run recorded its '
                  'poses at >= 90 Hz, no gap over 0.1 s'):
        assert f'| {title} | **PASS** |' in text
    for run in matrix.SHORT_RUNS:
        assert f'| {run} |' in text  # in the metrics table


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
