"""The leader paced by its followers' lag (cfc_core.pacing), in the core and in runs."""

import json
import math
import os

from cfc_bringup.run_main import main as run_main
from cfc_core.formation import load_formation
from cfc_core.leader_core import LeaderCore
from cfc_core.pacing import FormationPacer, PacingParameters
from cfc_core.parameters import VehicleParameters
from cfc_core.path import generate_path
from cfc_core.yielding import braking_distance
from helpers.cli import call_main
import pytest
from test_system import CONFIG, experiment_file

VEHICLE = VehicleParameters()
WEDGE = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
F1 = WEDGE.positions['f1']  # (-4.33, 2.5) in the leader's frame
STRAIGHT = generate_path([[0.0, 0.0], [150.0, 0.0]], VEHICLE.min_turning_radius)


def place(name, x, y, yaw):
    return WEDGE.world_positions(x, y, yaw)[name]


@pytest.mark.parametrize('lag, scale', [(-1.0, 1.0), (0.0, 1.0), (1.5, 1.0), (2.75, 0.5),
                                        (4.0, 0.0), (9.0, 0.0)])
def test_the_scale_is_one_within_lag_start_and_zero_from_lag_stop(lag, scale):
    assert PacingParameters().scale(lag) == pytest.approx(scale)


def test_a_lag_is_the_distance_behind_the_place_along_the_leaders_heading():
    yaw = math.radians(30.0)
    pacer = FormationPacer(WEDGE)
    px, py = place('f1', 10.0, 5.0, yaw)
    hx, hy = math.cos(yaw), math.sin(yaw)
    # f1 2 m behind its place and 1 m to its side; f2 0.5 m ahead of its place.
    pacer.take_state('f1', 0, px - 2.0 * hx - 1.0 * hy, py - 2.0 * hy + 1.0 * hx, yaw, 0.0)
    qx, qy = place('f2', 10.0, 5.0, yaw)
    pacer.take_state('f2', 0, qx + 0.5 * hx, qy + 0.5 * hy, yaw, 0.0)
    lags = pacer.lags(0, 10.0, 5.0, yaw)
    assert lags == {'f1': pytest.approx(2.0), 'f2': pytest.approx(-0.5)}
    pace = pacer.pace(0, 10.0, 5.0, yaw, 2.5, 0.3, 0.01)
    assert (pace.worst, pace.lag) == ('f1', pytest.approx(2.0))
    assert pace.cap == pytest.approx(2.5 * (4.0 - 2.0) / 2.5)


def test_a_state_missing_or_stale_counts_as_lag_stop():
    pacer = FormationPacer(WEDGE)
    x, y = place('f1', 0.0, 0.0, 0.0)
    pacer.take_state('f1', 0, x, y, 0.0, 0.0, receipt_ns=0)
    # Gated: f2 has no state of the instant.
    assert pacer.lags(0, 0.0, 0.0, 0.0)['f2'] == PacingParameters().lag_stop
    # Real time: f1 received 0.4 s ago is fresh, 0.5 s ago stale (stale_timeout 0.45 s).
    assert pacer.lags(0, 0.0, 0.0, 0.0, now_ns=400_000_000)['f1'] == pytest.approx(0.0)
    assert pacer.lags(0, 0.0, 0.0, 0.0, now_ns=500_000_000)['f1'] == 4.0
    assert not pacer.ready(0)
    pacer.take_state('f2', 0, *place('f2', 0.0, 0.0, 0.0), 0.0, 0.0)
    assert pacer.ready(0) and not pacer.ready(10_000_000)


def test_a_state_dropped_as_non_finite_is_in_and_counts_as_lag_stop():
    # In lockstep the leader answers instant t once every follower's state of t is in; a
    # follower's non-finite state of t is dropped, and must not hold the leader for ever.
    pacer = FormationPacer(WEDGE)
    pacer.take_state('f1', 0, *place('f1', 0.0, 0.0, 0.0), 0.0, 0.0)
    assert pacer.take_state('f2', 0, math.nan, 0.0, 0.0, 0.0) is False
    assert pacer.ready(0) and not pacer.ready(10_000_000)
    lags = pacer.lags(0, 0.0, 0.0, 0.0)
    assert lags == {'f1': pytest.approx(0.0), 'f2': PacingParameters().lag_stop}
    assert pacer.pace(0, 0.0, 0.0, 0.0, 2.5, 0.3, 0.01).cap == 0.0
    # Its next good state counts again.
    pacer.take_state('f1', 10_000_000, *place('f1', 0.0, 0.0, 0.0), 0.0, 0.0)
    pacer.take_state('f2', 10_000_000, *place('f2', 0.0, 0.0, 0.0), 0.0, 0.0)
    assert pacer.ready(10_000_000)
    assert pacer.lags(10_000_000, 0.0, 0.0, 0.0)['f2'] == pytest.approx(0.0)


def test_the_cap_falls_at_once_and_rises_at_the_profiles_acceleration():
    pacer = FormationPacer(WEDGE)
    pacer.take_state('f1', 0, *place('f1', 0.0, 0.0, 0.0), 0.0, 0.0)
    pacer.take_state('f2', 0, place('f2', 0.0, 0.0, 0.0)[0] - 5.0,
                     place('f2', 0.0, 0.0, 0.0)[1], 0.0, 0.0)
    assert pacer.pace(0, 0.0, 0.0, 0.0, 2.5, 0.3, 0.01).cap == 0.0  # 5 m behind
    pacer.take_state('f2', 10_000_000, *place('f2', 0.0, 0.0, 0.0), 0.0, 0.0)
    pacer.take_state('f1', 10_000_000, *place('f1', 0.0, 0.0, 0.0), 0.0, 0.0)
    caps = [pacer.pace(10_000_000, 0.0, 0.0, 0.0, 2.5, 0.3, 0.01).cap for _ in range(3)]
    assert caps == pytest.approx([0.003, 0.006, 0.009])


def test_pacing_parameters_are_validated():
    with pytest.raises(ValueError, match='lag_stop must be above lag_start'):
        PacingParameters(lag_start=2.0, lag_stop=2.0)
    with pytest.raises(ValueError, match='stale_timeout'):
        PacingParameters(stale_timeout=0.0)


def test_a_paced_leader_drives_at_the_cap_and_says_so():
    core = LeaderCore(STRAIGHT, VEHICLE, started=True, formation=WEDGE,
                      pacing=PacingParameters())
    free = LeaderCore(STRAIGHT, VEHICLE, started=True)
    for k in range(2):
        t = k * 10_000_000
        fx, fy = place('f1', 20.0, 0.0, 0.0)
        core.take_state('f1', t, fx, fy, 0.0, 2.5)
        gx, gy = place('f2', 20.0, 0.0, 0.0)
        core.take_state('f2', t, gx - 3.0, gy, 0.0, 2.5)  # 3 m behind: the cap is 1 m/s
        step = core.update(t, 20.0, 0.0, 0.0, 2.5)
        reference = free.update(t, 20.0, 0.0, 0.0, 2.5)
    assert step.paced and (step.lagging, step.lag) == ('f2', pytest.approx(3.0))
    assert not reference.paced
    # Cruising at 2.5 m/s the profile's feed-forward holds the speed against friction,
    # k_d m V = 37.5 N; capped at 1 m/s the loop asks 15 + 150 (1 - 2.5) N: -50 N, its limit.
    assert reference.throttle_force == pytest.approx(37.5)
    assert step.throttle_force == -VEHICLE.max_throttle_force


def cfc_run(path, *args):
    return call_main(run_main, 'cfc-run', path, '--no-progress', *args)


@pytest.mark.parametrize('pacing, message', [
    ('yes', 'pacing must be true, false or a mapping of lag_start, lag_stop, '
            "stale_timeout, not 'yes'"),
    ({'lag_start': 3.0, 'lag_stop': 2.0}, 'pacing.lag_stop must be above lag_start (3)'),
    ({'lag_stop': float('nan')}, 'pacing.lag_stop must be a finite number'),
    ({'lag': 1.0}, "pacing: unknown key 'lag'")])
def test_an_experiment_with_bad_pacing_is_one_line_and_exit_2(tmp_path, pacing, message):
    path = experiment_file(tmp_path, pacing=pacing)
    code, _, err = cfc_run(path, '--engine', 'direct')
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert err.startswith(f'cfc-run: {path}: ')
    assert not os.path.exists(tmp_path / 'run')


def run_metrics(tmp_path, name):
    code, _, err = cfc_run(os.path.join(CONFIG, 'experiments', f'{name}.yaml'),
                           '--engine', 'direct', '--output', str(tmp_path / name))
    assert code == 0, err[-2000:]
    return json.loads((tmp_path / name / 'metrics.json').read_text())


@pytest.mark.system
def test_a_stalled_follower_is_waited_for_with_pacing_and_left_behind_without(tmp_path):
    # f2 stalls at 25 s for 8 s (config/experiments/stall_*straight.yaml).
    alone = run_metrics(tmp_path, 'stall_straight')
    paced = run_metrics(tmp_path, 'stall_paced_straight')
    # Without pacing the leader drives on at 2.5 m/s: f2, braked to rest for most of
    # the 8 s, ends more than 2.5 * (8 - 2) m behind its place.
    assert alone['leader_paced_time'] == 0.0
    assert alone['follower_max_lag']['f2']['lag'] > 15.0
    # With it the leader stops once f2 is lag_stop (4 m) behind, within its braking
    # distance at cruise: f2 never falls further behind than the two together.
    bound = PacingParameters().lag_stop + braking_distance(2.5, VEHICLE)
    assert paced['follower_max_lag']['f2']['lag'] < bound
    assert paced['follower_max_lag']['f1']['lag'] < bound
    assert 25.0 < paced['follower_max_lag']['f2']['time'] < 33.0 + 10.0
    # It was slowed for a while, it finished the path, later, and nobody touched.
    assert paced['leader_paced_time'] > 8.0
    assert paced['leader_done_time'] > alone['leader_done_time']
    for metrics in (alone, paced):
        assert metrics['leader_yield_time'] == 0.0
        assert metrics['min_body_clearance'] >= 0.5
