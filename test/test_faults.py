"""Scheduled faults: a vehicle that applies none of its commands for a while."""

import os

from cfc_bringup.experiment import load_experiment, stall_windows
from cfc_bringup.node_parameters import node_parameters
from cfc_bringup.run_main import main
from cfc_core.parameters import VehicleParameters
from cfc_core.vehicle_core import stall_pairs, VehicleCore
from helpers.cli import call_main
import pytest
from test_system import experiment_file

STEP = 10_000_000  # [ns]


def stepped(windows, seconds=3.0, throttle=40.0):
    """Run a vehicle in lockstep with a command at every state; return its samples."""
    core = VehicleCore(VehicleParameters(), 0.0, 0.0, 0.0, STEP, command_timeout=0.2)
    core.set_stalls(windows)
    samples = []
    for k in range(int(round(seconds * 1e9 / STEP)) + 1):
        assert core.lockstep_to(k * STEP)  # the answer of the last state is in
        samples.append(core.sample())
        core.take_command(k * STEP, throttle, 0.0)
    return core, samples


def test_a_stalled_vehicle_brakes_once_its_last_applied_command_times_out():
    core, samples = stepped([(1_000_000_000, 2_000_000_000)])
    # The commands of 1.00 ... 1.99 s are taken (each step got its answer) but not
    # applied; the last applied one, of 0.99 s, is older than 0.2 s from 1.20 s on, up
    # to the state of 2.00 s; the command of 2.00 s applies.
    timed_out = [s.t_ns for s in samples if s.command_timed_out]
    assert timed_out == [0] + [1_200_000_000 + k * STEP for k in range(81)]
    assert core.stalled_commands == 100
    # It sped up to 1.19 s, slowed while braking (to rest: braking does not reverse) and
    # drives again after.
    speeds = [s.speed for s in samples]
    assert all(b > a for a, b in zip(speeds[1:120], speeds[2:120]))
    assert all(b <= a for a, b in zip(speeds[120:201], speeds[121:201]))
    assert speeds[200] < speeds[119] and speeds[300] > speeds[200]


def test_without_a_stall_and_with_a_window_of_no_length_nothing_changes():
    _, free = stepped([])
    _, empty = stepped([(1_000_000_000, 1_000_000_000)])
    assert free == empty
    assert [s.t_ns for s in free if s.command_timed_out] == [0]


def test_the_stall_windows_parameter_is_read_by_one_rule():
    assert stall_pairs([2.0, 3.0, 5.0, 5.5]) == [
        (2_000_000_000, 3_000_000_000), (5_000_000_000, 5_500_000_000)]
    assert stall_pairs([0.0, 0.0]) == [(0, 0)]
    for values, message in (([1.0], 'must hold pairs'),
                            ([1.0, float('nan')], 'must hold finite times [s], not nan'),
                            ([3.0, 2.0], 'a stall must end at or after its start (3 s)'),
                            ([True, 2.0], 'must hold finite times')):
        with pytest.raises(ValueError) as error:
            stall_pairs(values)
        assert message in str(error.value) and str(error.value).startswith('stall_windows')


def test_the_vehicles_get_their_windows_in_lockstep_and_at_the_leaders_start_in_real_time(
        tmp_path):
    faults = [{'at': 20.0, 'vehicle': 'f2', 'stall': 4.0},
              {'at': 2.0, 'vehicle': 'f2', 'stall': 1.0}]
    for clock in ('lockstep', 'realtime'):
        experiment = load_experiment(experiment_file(tmp_path / clock, faults=faults,
                                                     clock=clock))
        assert [(f.at, f.vehicle, f.stall) for f in experiment.faults] == [
            (2.0, 'f2', 1.0), (20.0, 'f2', 4.0)]  # in time order
        windows = {robot: values['stall_windows'] for robot, executable, values
                   in node_parameters(experiment) if executable == 'vehicle_sim'}
        # In real time the run sets them as the leader starts, from its stamp.
        expected = [2.0, 3.0, 20.0, 24.0] if clock == 'lockstep' else [0.0, 0.0]
        assert windows == {'leader': [0.0, 0.0], 'f1': [0.0, 0.0], 'f2': expected}
        assert stall_windows(experiment.faults, 'f2', 100.0) == [102.0, 103.0, 120.0, 124.0]


@pytest.mark.parametrize('faults, message', [
    ({'at': 1.0}, 'faults must be a list of {at, vehicle, stall}'),
    ([{'at': 1.0, 'vehicle': 'f2'}], "faults[1]: missing key 'stall'"),
    ([{'at': 1.0, 'vehicle': 'f2', 'stall': 1.0, 'why': 'x'}],
     "faults[1]: unknown key 'why' (allowed: at, stall, vehicle)"),
    ([{'at': 1.0, 'vehicle': 'f9', 'stall': 1.0}],
     "faults[1].vehicle: 'f9' is not a vehicle of wedge3 (leader, f1, f2)"),
    ([{'at': -1.0, 'vehicle': 'f2', 'stall': 1.0}],
     'faults[1].at must be a finite number >= 0 s, not -1.0'),
    ([{'at': 1.0, 'vehicle': 'f2', 'stall': 0.0}],
     'faults[1].stall must be a finite number > 0 s, not 0.0'),
    ([{'at': 1.0, 'vehicle': 'f2', 'stall': 'long'}],
     "faults[1].stall must be a finite number > 0 s, not 'long'"),
    ([{'at': 60.0, 'vehicle': 'f2', 'stall': 1.0}],
     'faults[1].at: 60 s is beyond the time limit (60 s)'),
    ([{'at': 58.0, 'vehicle': 'f2', 'stall': 3.0}],
     'faults[1].stall: the stall would end at 61 s, after the time limit (60 s)'),
    ([{'at': 10.0, 'vehicle': 'f2', 'stall': 5.0}, {'at': 12.0, 'vehicle': 'f2', 'stall': 1.0}],
     'faults[2]: overlaps the stall of f2 from 10 s'),
])
def test_bad_faults_are_one_line_exit_2_naming_the_file_and_field(
        tmp_path, monkeypatch, faults, message):
    monkeypatch.chdir(tmp_path)
    path = experiment_file(tmp_path, faults=faults)  # time_limit 60
    code, _, err = call_main(main, 'cfc-run', path)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.strip() == f'cfc-run: {os.path.abspath(path)}: {message}', err
    assert not (tmp_path / 'run').exists()


def test_a_time_limit_before_a_fault_ends_is_refused_on_the_command_line(tmp_path,
                                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = experiment_file(tmp_path, faults=[{'at': 20.0, 'vehicle': 'f1', 'stall': 5.0}])
    code, _, err = call_main(main, 'cfc-run', path, '--time-limit', '22')
    assert code == 2 and err.strip().endswith(
        'faults[1].stall: the stall would end at 25 s, after --time-limit (22 s)'), err
