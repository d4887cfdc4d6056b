"""
Formation change while driving (SPEC section 9).

The morph at known values, the schedule's refusals, a wedge turned into a vee on the
direct engine, the same change over DDS in lockstep message for message, and the live
service's refusals.
"""

from dataclasses import replace
import json
import math
import os
import re
import signal
import subprocess
import time

from cfc_analysis.analysis import read_run
from cfc_bringup.change_main import main as change_main
from cfc_bringup.run_main import main as run_main
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore
from cfc_core.formation import build_formation, load_formation
from cfc_core.formation_change import blend, FormationSchedule, smoothstep
from cfc_core.obstacles import RepulsionParameters
from cfc_core.parameters import VehicleParameters
from helpers.cli import call_main
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from test_direct import run
from test_system import CONFIG, experiment_file, RUN, stop_run

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHANGE = [os.path.join(TOP, 'scripts', 'cfc-change')]
WEDGE = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
VEE = load_formation(os.path.join(CONFIG, 'formations', 'vee3.yaml'))


def test_smoothstep_is_clamped_and_flat_at_both_ends():
    assert [smoothstep(u) for u in (-1.0, 0.0, 0.25, 0.5, 1.0, 2.0)] == pytest.approx(
        [0.0, 0.0, 0.15625, 0.5, 1.0, 1.0])
    h = 1e-6
    assert smoothstep(h) / h < 1e-5 and (1.0 - smoothstep(1.0 - h)) / h < 1e-5


def test_the_blend_is_a_then_b_with_positions_lengths_and_directions_in_between():
    assert blend(WEDGE, VEE, 0.0) is WEDGE and blend(WEDGE, VEE, 1.0) is VEE
    half = blend(WEDGE, VEE, 0.5)
    # f1 from (-4.33, 2.5) to (4.33, 2.5): beside the leader half way
    assert half.positions['f1'] == pytest.approx((0.0, 2.5))
    lengths = {(e.a, e.b): e.desired_length for e in half.edges}
    assert lengths[('f1', 'leader')] == pytest.approx(2.5)  # |p_f1(s) - p_leader(s)|
    assert lengths[('f1', 'f2')] == pytest.approx(5.0)
    constants = {(e.a, e.b): e.spring_constant for e in half.edges}
    assert constants[('f1', 'leader')] == pytest.approx(1.5)  # wedge 1.0, vee 2.0
    springs = {s.follower: s for s in half.torsional_springs}
    assert springs['f1'].constant == pytest.approx(4.5)  # 3.0 and 6.0
    assert springs['f1'].desired_direction == pytest.approx((0.0, -1.0))  # f1 to the leader
    assert half.repulsion == WEDGE.repulsion


def formation(edges, springs=(), lengths=None):
    document = {'leader': 'leader', 'positions': {'f1': [-4.0, 3.0], 'f2': [-4.0, -3.0]},
                'edges': [{'vehicles': list(pair), 'k': k} for pair, k in edges],
                'torsional_springs': [{'follower': f, 'reference': r, 'k_t': k}
                                      for f, r, k in springs]}
    for index, length in (lengths or {}).items():
        document['edges'][index]['desired_length'] = length
    return build_formation(document, 'test')


def test_an_edge_of_one_formation_only_is_ramped_in_or_out():
    a = formation([(('f1', 'leader'), 1.0), (('f2', 'leader'), 2.0)], [('f2', 'leader', 3.0)])
    b = formation([(('f1', 'leader'), 1.0), (('f2', 'f1'), 4.0)], [('f2', 'f1', 5.0)])
    for s in (0.1, 0.5, 0.9):
        mixed = blend(a, b, s)
        k = {frozenset((e.a, e.b)): e.spring_constant for e in mixed.edges}
        assert k[frozenset(('f2', 'leader'))] == pytest.approx((1 - s) * 2.0)
        assert k[frozenset(('f1', 'f2'))] == pytest.approx(s * 4.0)
        k_t = {(t.follower, t.reference): t.constant for t in mixed.torsional_springs}
        assert k_t == pytest.approx({('f2', 'leader'): (1 - s) * 3.0, ('f2', 'f1'): s * 5.0})


def test_a_desired_length_not_from_the_positions_keeps_its_excess():
    a = formation([(('f1', 'leader'), 1.0), (('f2', 'leader'), 1.0)], lengths={0: 6.0})
    b = formation([(('f1', 'leader'), 1.0), (('f2', 'leader'), 1.0)], lengths={0: 4.0})
    # the same places: DL goes from 6 (1 m over the geometric 5) to 4 (1 m under)
    for s in (0.0, 0.25, 0.5, 1.0):
        lengths = {(e.a, e.b): e.desired_length for e in blend(a, b, s).edges}
        assert lengths[('f1', 'leader')] == pytest.approx(5.0 + (1 - s) * 1.0 - s * 1.0)


def test_the_schedule_has_no_step_in_any_desired_quantity():
    schedule = FormationSchedule(WEDGE)
    schedule.add(VEE, 10.0, 5.0)
    assert schedule.at(9.99) is WEDGE and schedule.at(15.0) is VEE and schedule.at(99) is VEE

    def state(t):
        f = schedule.at(t)
        return np.array([*np.ravel(list(f.positions.values())),
                         *[e.desired_length for e in f.edges],
                         *np.ravel([s.desired_direction for s in f.torsional_springs])])
    times = np.arange(9.0, 16.0, 0.01)
    steps = np.abs(np.diff([state(t) for t in times], axis=0)).max()
    # smoothstep's steepest slope is 1.5/T: the places (8.66 m in 5 s) move at most
    # 1.5 * 8.66 / 5 m/s, 26 mm per 10 ms step (a step in a place would be metres)
    assert steps <= 1.5 * 8.660254 / 5.0 * 0.01 * 1.001
    # smoothstep starts flat: 10 ms in, the places have gone 3 (0.01/5)^2 of the way
    assert np.abs(state(10.01) - state(10.0)).max() <= 3 * (0.01 / 5.0) ** 2 * 8.660254 * 1.001


@pytest.mark.parametrize('target, start, duration, message', [
    (VEE, 12.0, 5.0, 'a change to vee3 is under way or scheduled from 10 s to 15 s'),
    (load_formation(os.path.join(CONFIG, 'formations', 'wedge5.yaml')), 20.0, 5.0,
     'formation wedge5 has other vehicles than vee3 (with f3, f4)'),
    (WEDGE, 20.0, 0.0, 'transition must be a finite number > 0 s, not 0.0'),
    (WEDGE, 20.0, math.nan, 'transition must be a finite number'),
    (WEDGE, -1.0, 2.0, 'start must be a finite number >= 0 s, not -1.0')])
def test_a_change_is_refused_with_its_reason_and_changes_nothing(
        target, start, duration, message):
    schedule = FormationSchedule(WEDGE)
    schedule.add(VEE, 10.0, 5.0)
    with pytest.raises(ValueError, match=message.replace('(', r'\(').replace(')', r'\)')):
        schedule.add(target, start, duration)
    assert len(schedule.changes) == 1 and schedule.final is VEE
    with pytest.raises(ValueError, match='its constants are those of its file'):
        schedule.set_base(WEDGE.with_constants({'formation.f1-leader.k': 2.0}))


def test_a_change_to_other_neighbours_watches_them_from_its_acceptance():
    a = formation([(('f1', 'leader'), 1.0), (('f2', 'leader'), 1.0)])
    b = formation([(('f1', 'leader'), 1.0), (('f2', 'f1'), 1.0)])
    # Without the vehicles' repulsion f2 tracks only its neighbours: f1 is new to it.
    off = replace(a, vehicle_repulsion=RepulsionParameters(gain=0.0))
    core = FollowerCore(off, 'f2', VehicleParameters(), ControllerGains())
    assert core.watched == ('leader',) and core.nearby == ()
    assert core.add_change(b, 5.0, 2.0) == ['f1']
    assert set(core.watched) == {'leader', 'f1'} and 'f1' in core.tracks
    # With it (the default) f2 tracks f1 from the start, nearby; the change watches it.
    core = FollowerCore(a, 'f2', VehicleParameters(), ControllerGains())
    assert core.watched == ('leader',) and core.nearby == ('f1',)
    assert core.add_change(b, 5.0, 2.0) == []  # nothing new to subscribe to
    assert set(core.watched) == {'leader', 'f1'} and core.nearby == ()


def direct_run(tmp_path, name, **settings):
    path = experiment_file(tmp_path / name, name=name, output=str(tmp_path / name / 'run'),
                           **settings)
    run(path, '--engine', 'direct')
    return tmp_path / name / 'run'


def desired_lengths(bag):
    """Return {edge: [(t, DL), ...]} from /formation/energy."""
    series = {}
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == '/formation/energy']
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            t = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
            for edge in message.edges:
                series.setdefault(f'{edge.vehicle_a}-{edge.vehicle_b}', []).append(
                    (t, edge.desired_length))
    return series


@pytest.mark.system
def test_a_wedge_changed_into_a_vee_ends_within_the_vees_cruise_band(tmp_path):
    changed = direct_run(tmp_path, 'change', time_limit=120, changes=[
        {'at': 25.0, 'formation': 'vee3', 'transition': 10.0}])
    vee = direct_run(tmp_path, 'vee', time_limit=120,
                     formation=os.path.join(CONFIG, 'formations', 'vee3.yaml'))
    metrics = json.loads((changed / 'metrics.json').read_text())
    band = json.loads((vee / 'metrics.json').read_text())['settling_limit']
    assert metrics['changes'] == [{'formation': 'vee3', 'start': pytest.approx(25.0, abs=0.02),
                                   'end': pytest.approx(35.0, abs=0.02)}]
    assert metrics['change_settling_time'] is not None
    # Once re-settled, its free-length error is within the band of a vee started as one.
    assert metrics['free_length_error_rms_after_change'] <= band
    data = read_run(changed / 'bag')
    leader = data.poses['leader']
    for name in ('f1', 'f2'):  # ahead of the leader, as a vee
        assert data.poses[name][-1, 1] > leader[-1, 1] + 2.0
    # No desired length jumps: a 10 ms step moves it by at most a few millimetres.
    for edge, samples in desired_lengths(changed / 'bag').items():
        values = np.array(samples)
        assert np.abs(np.diff(values[:, 1])).max() < 0.02, edge
        assert values[0, 1] == pytest.approx(5.0) and values[-1, 1] == pytest.approx(5.0)


@pytest.mark.parametrize('changes, message', [
    ([{'at': 10.0, 'formation': 'wedge5', 'transition': 5.0}],
     'changes[1].formation: formation wedge5 has other vehicles than wedge3'),
    ([{'at': 10.0, 'formation': 'vee3', 'transition': 0.0}],
     'changes[1]: transition must be a finite number > 0'),
    ([{'at': 70.0, 'formation': 'vee3', 'transition': 5.0}],
     'changes[1].at: 70 s is beyond the time limit (60 s)'),
    ([{'at': 58.0, 'formation': 'vee3', 'transition': 5.0}],
     'changes[1].transition: the change would end at 63 s, after the time limit'),
    ([{'at': 10.0, 'formation': 'vee3', 'transition': 5.0},
      {'at': 12.0, 'formation': 'wedge3', 'transition': 5.0}],
     'changes[2].at: 12 s is before the change before it ends (15 s)'),
    ([{'at': 10.0, 'formation': 'no_such_formation', 'transition': 5.0}],
     'changes[1].formation: '),
    ([{'at': 10.0, 'formation': 'vee3'}], "changes[1]: missing key 'transition'")])
def test_a_bad_scheduled_change_is_one_line_and_exit_2(tmp_path, changes, message):
    path = experiment_file(tmp_path, changes=changes)
    code, _, err = call_main(run_main, 'cfc-run', path, '--no-progress', '--engine', 'direct')
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert path in err and message in err, err
    assert not os.path.exists(tmp_path / 'run')


def cfc_change(domain, *args):
    # A loaded machine's discovery takes seconds: every call waits up to 60 s for the
    # service (but the one that finds none, which says how long it waits).
    wait = [] if '--wait' in args else ['--wait', '60']
    return subprocess.run([*CHANGE, '--domain-id', domain, *wait, *args],
                          capture_output=True, text=True, timeout=200)


def pose_at(series, t):
    """Return (x, y) of a (N, 4) pose series at time ``t``."""
    i = min(int(np.searchsorted(series[:, 0], t)), len(series) - 1)
    return series[i, 1], series[i, 2]


WEDGE_SECONDS = 6.0  # [s] of the wedge judged after the live change back to it


@pytest.mark.system
def test_a_scheduled_and_a_live_change_in_real_time_and_the_services_refusals(tmp_path):
    # In real time the scheduled change goes out at the run's first instant; a live one
    # through scripts/cfc-change, refused with its reason while the first is under way.
    # At 2 m/s the leader reaches the path's end at about 80 s: time for the live
    # change on a busy machine, and 6 s of the wedge after it.
    # The robot layout: a process per robot (less CPU than one per node; the change's
    # messages and services are the same in every layout).
    path = experiment_file(tmp_path, time_limit=150, cruise_speed=2.0, layout='robot',
                           changes=[{'at': 1.0, 'formation': 'vee3', 'transition': 8.0}])
    process = subprocess.Popen([*RUN, path, '--no-progress'], stderr=subprocess.PIPE,
                               text=True)
    try:
        domain = process.stderr.readline().split('ROS domain ')[1].split(',')[0]
        deadline = time.monotonic() + 60
        while 'starting the leader' not in process.stderr.readline():
            assert time.monotonic() < deadline and process.poll() is None
        started = time.monotonic()
        # the orchestrator says when the monitor has accepted the scheduled change
        while 'changing to vee3' not in process.stderr.readline():
            assert time.monotonic() < deadline and process.poll() is None
        for args, message in (
                (['wedge3', '5'], 'a change to vee3 is under way or scheduled'),
                (['no_such_formation', '5'], 'no_such_formation.yaml'),
                (['wedge5', '5'], 'formation wedge5 has other vehicles than vee3'),
                (['wedge3', '0'], 'transition must be a finite number > 0 s'),
                (['wedge3', '5', '--start', '1.0'], 'is before the latest instant')):
            # cfc-change's main in this process (the wrapper runs for the accepted one)
            code, _, err = call_main(change_main, 'cfc-change', '--domain-id', domain,
                                     '--wait', '60', *args)
            assert code == 1 and message in err, err
        # The first is done at 9 s; the followers, which overtake the leader as it
        # speeds up (their terminal speed is 3.3 m/s), are 2.8 m ahead of it at 16 s and in
        # the vee, 4.6 m ahead, by 18 s (the same run on the direct engine).
        time.sleep(max(0.0, started + 20.0 - time.monotonic()))
        accepted = cfc_change(domain, 'wedge3', '4')
        assert accepted.returncode == 0, accepted.stderr
        assert 'changing to wedge3' in accepted.stdout
        # 6 s of the wedge after the change back (in real time its times are the clock's),
        # however long the call took on a busy machine; then Ctrl-C, as a user ends it.
        ends = float(re.search(r' to ([0-9.]+) s \(change', accepted.stdout).group(1))
        while time.time() < ends + WEDGE_SECONDS + 0.5 and process.poll() is None:
            time.sleep(0.1)
        stopped = process.poll() is None  # else the leader reached the path's end first
        if stopped:
            process.send_signal(signal.SIGINT)
        process.stderr.read()
        assert process.wait(timeout=120) == (130 if stopped else 0)
    finally:
        stop_run(process)
    data = read_run(tmp_path / 'run' / 'bag')
    assert [name for _, _, name in data.changes] == ['vee3', 'wedge3']  # refusals: nothing
    (_, _, _), (back, wedge_done, _) = data.changes
    leader = data.poses['leader']
    end = leader[-1, 0]
    # The live change waits for its service (seconds on a busy machine): the run must
    # still hold 6 s of the wedge after it.
    assert end >= wedge_done + WEDGE_SECONDS, \
        f'the change back ended at {wedge_done:.1f} s of {end:.1f}'
    # Judged 6 s into the wedge (on the direct engine the followers are then 7 m behind
    # the leader), not at the bag's end: after the Ctrl-C the nodes stop one by one
    # (seconds on a busy machine), and a leader braking to rest while its followers are
    # still controlled lets them close up on it.
    wedge = wedge_done + WEDGE_SECONDS
    for name in ('f1', 'f2'):  # ahead of the leader in the vee, behind it in the wedge
        assert pose_at(data.poses[name], back)[0] > pose_at(leader, back)[0] + 2.0
        assert pose_at(data.poses[name], wedge)[0] < pose_at(leader, wedge)[0] - 2.0


def test_cfc_change_without_a_run_is_one_line_and_exit_2(ros_domain):
    result = cfc_change(str(ros_domain.domain_id), '--wait', '3', 'vee3', '5')
    assert result.returncode == 2
    assert result.stderr.strip() == (f'cfc-change: no /formation/change on domain '
                                     f'{ros_domain.domain_id} (is a run going?)')


# --- refusals of the command line, in process (issue 23, item 7) ----------------------

@pytest.mark.parametrize('changes, limit, message', [
    ([{'at': 50.0, 'formation': 'vee3', 'transition': 5.0}], '30',
     'changes[1].at: 50 s is beyond --time-limit (30 s)'),
    ([{'at': 25.0, 'formation': 'vee3', 'transition': 10.0}], '30',
     'changes[1].transition: the change would end at 35 s, after --time-limit (30 s)')])
def test_a_time_limit_before_a_scheduled_change_ends_is_refused_as_the_files(
        tmp_path, monkeypatch, capsys, changes, limit, message):
    from cfc_bringup import run_main
    path = experiment_file(tmp_path, time_limit=60, changes=changes)
    monkeypatch.setattr('sys.argv', ['cfc-run', path, '--time-limit', limit,
                                     '--engine', 'direct', '--no-progress'])
    assert run_main.main() == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f'cfc-run: {path}: ') and message in err, err
    assert not os.path.exists(tmp_path / 'run')


def test_the_command_lines_time_limit_is_checked_by_the_files_rule(tmp_path):
    from cfc_bringup.experiment import check_time_limit, load_experiment
    path = experiment_file(tmp_path, time_limit=60, changes=[
        {'at': 50.0, 'formation': 'vee3', 'transition': 5.0}])
    experiment = load_experiment(path)
    check_time_limit(experiment, 55.0, path)  # done by then: accepted
    with pytest.raises(ValueError, match=r'changes\[1\]\.transition: .* after --time-limit'):
        check_time_limit(experiment, 54.0, path)
    with pytest.raises(ValueError, match=r'changes\[1\]\.at: .* beyond the time limit \(40'):
        load_experiment(experiment_file(tmp_path, time_limit=40, changes=[
            {'at': 50.0, 'formation': 'vee3', 'transition': 5.0}]))


@pytest.mark.parametrize('limit', ['inf', 'nan', '0', '-5'])
def test_a_time_limit_not_finite_and_positive_is_one_line_and_exit_2(
        tmp_path, monkeypatch, capsys, limit):
    from cfc_bringup import run_main
    monkeypatch.setattr('sys.argv', ['cfc-run', experiment_file(tmp_path), '--time-limit',
                                     limit, '--engine', 'direct'])
    assert run_main.main() == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        f'cfc-run: --time-limit must be a finite number > 0, not {float(limit)!r}']


@pytest.mark.parametrize('node, reason', [
    ('/f1/fol lower', 'node name must not contain characters other than alphanumerics'),
    ('/1f/follower', 'namespace must not have a token that starts with a number'),
    ('/f1//follower', "namespace must not end with a '/'"),
    ('/f1/follower-x', 'node name must not contain characters other than alphanumerics'),
    ('f1/follower', 'give the fully qualified node name')])
def test_cfc_param_refuses_an_invalid_node_name_before_any_participant(
        monkeypatch, capsys, node, reason):
    from cfc_bringup import param_main

    def no_participant(*args):
        raise AssertionError('a DDS participant was created')
    monkeypatch.setattr(param_main, 'run_client', no_participant)
    for argv in (['list', node], ['get', node, 'controller.force_gain'],
                 ['set', node, 'controller.force_gain', '1.0']):
        assert param_main.main(['--domain-id', '61', *argv]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and reason in err, err
        assert err.startswith(f'cfc-param: {node!r}') or 'fully qualified' in err, err


@pytest.mark.parametrize('main, argv, message', [
    ('param_main', ['--domain-id', '61', 'lst', '/f1/follower'],
     "cfc-param: argument command: invalid choice: 'lst'"),
    ('param_main', ['--domain-id', 'x', 'list', '/f1/follower'],
     "cfc-param: argument --domain-id: invalid int value: 'x'"),
    ('change_main', ['--domain-id', '61', 'vee3', 'abc'],
     "cfc-change: argument transition: invalid float value: 'abc'"),
    ('change_main', ['--domain-id', '61'], 'cfc-change: the following arguments are required')])
def test_a_usage_error_is_one_line_and_exit_2(monkeypatch, capsys, main, argv, message):
    import importlib
    module = importlib.import_module(f'cfc_bringup.{main}')
    with pytest.raises(SystemExit) as stop:
        module.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith(message), err


@pytest.mark.parametrize('wait', ['nan', 'inf', '0', '-1'])
def test_cfc_change_refuses_a_wait_not_finite_and_positive(monkeypatch, capsys, wait):
    from cfc_bringup import change_main
    assert change_main.main(['--domain-id', '61', '--wait', wait, 'vee3', '5']) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f'cfc-change: --wait must be a finite number > 0, not {float(wait)!r}']
