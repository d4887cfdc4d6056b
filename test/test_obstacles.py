"""
Obstacles (SPEC section 9).

The repulsion law at closed-form values, the experiment's refusals, and the followers
through a gate and past a corner on the direct engine.
"""

import json
import math
import os

from cfc_analysis.analysis import free_length_error_rms, read_run
from cfc_analysis.claims import SAFETY_MARGIN
from cfc_bringup.experiment import load_experiment
from cfc_bringup.run_main import main as run_main
from cfc_core.obstacles import (body_clearance, build_obstacles, build_timed_obstacles,
                                check_course, Obstacle, obstacle_sets, ObstacleSchedule,
                                repulsion, RepulsionParameters)
from cfc_core.parameters import VehicleParameters
from cfc_core.path import load_path
from helpers.cli import call_main
import numpy as np
import pytest
from test_system import CONFIG, experiment_file

VEHICLE = VehicleParameters()
LAW = RepulsionParameters(gain=1.0, sensing_range=3.0, min_clearance=0.1)
HALF = 0.5 * VEHICLE.body_width


def khatib(d, law=LAW):
    """SPEC section 9's force magnitude at clearance d (uncapped)."""
    return law.gain * (1.0 / d - 1.0 / law.sensing_range) / d ** 2


@pytest.mark.parametrize('lateral', [1.5, 2.0, 3.0, 3.4])
def test_an_obstacle_abeam_of_the_reference_point_is_the_spec_law(lateral):
    # abeam of the rear axle, on the left: SPEC's d = |r - c| - R - w/2 and n = (r - c)/|r - c|
    obstacle = Obstacle(0.0, lateral, 0.5)
    d, n = body_clearance(0.0, 0.0, 0.0, VEHICLE, obstacle)
    assert d == pytest.approx(lateral - 0.5 - HALF)
    assert n == pytest.approx((0.0, -1.0))
    (entry,) = repulsion([obstacle], 0.0, 0.0, 0.0, VEHICLE, LAW)
    assert entry.clearance == pytest.approx(d)
    assert entry.force == pytest.approx((0.0, -khatib(d)))
    assert entry.potential == pytest.approx(0.5 * (1.0 / d - 1.0 / 3.0) ** 2)


def test_the_law_turns_with_the_vehicle_and_points_away_from_the_obstacle():
    yaw = math.radians(40.0)
    # 2 m to the vehicle's right, abeam of the middle of the body
    middle = 0.5 * VEHICLE.wheelbase
    cx = middle * math.cos(yaw) + 2.0 * math.sin(yaw)
    cy = middle * math.sin(yaw) - 2.0 * math.cos(yaw)
    (entry,) = repulsion([Obstacle(cx, cy, 0.5)], 0.0, 0.0, yaw, VEHICLE, LAW)
    d = 2.0 - 0.5 - HALF
    assert entry.clearance == pytest.approx(d)
    away = (-math.sin(yaw), math.cos(yaw))  # the vehicle's left
    assert entry.force == pytest.approx((khatib(d) * away[0], khatib(d) * away[1]))


def test_ahead_the_clearance_is_to_the_front_of_the_body():
    front = VEHICLE.wheelbase + VEHICLE.body_overhang
    d, n = body_clearance(0.0, 0.0, 0.0, VEHICLE, Obstacle(front + 1.5, 0.0, 0.5))
    assert d == pytest.approx(1.0)
    assert n == pytest.approx((-1.0, 0.0))  # pushed back
    # off a corner: the distance to the corner
    d, n = body_clearance(0.0, 0.0, 0.0, VEHICLE, Obstacle(front + 0.3, HALF + 0.4, 0.1))
    assert d == pytest.approx(0.5 - 0.1)
    assert n == pytest.approx((-0.6, -0.8))


def test_zero_at_and_beyond_the_sensing_range_and_finite_below_the_cap():
    at_range = Obstacle(0.0, 3.0 + 0.5 + HALF, 0.5)
    assert repulsion([at_range], 0.0, 0.0, 0.0, VEHICLE, LAW) == ()
    assert LAW.magnitude(3.0) == 0.0 and LAW.potential(3.0) == 0.0
    assert LAW.magnitude(2.999) == pytest.approx(khatib(2.999), rel=1e-12)  # 1.2e-5 N
    capped = LAW.magnitude(0.1)
    assert capped == pytest.approx(khatib(0.1))
    for d in (0.05, 0.0, -0.2, -5.0):  # closer than d_min, touching, overlapping
        assert LAW.magnitude(d) == capped
    # a centre inside the body: finite, pushing the body off through its nearest side
    (entry,) = repulsion([Obstacle(0.3, 0.2, 0.05)], 0.0, 0.0, 0.0, VEHICLE, LAW)
    assert entry.clearance == pytest.approx(-(HALF - 0.2) - 0.05)
    assert entry.force == pytest.approx((0.0, -capped))
    assert all(math.isfinite(v) for v in entry.force)


def test_the_force_is_minus_the_gradient_of_the_potential_and_both_are_continuous():
    for d in np.linspace(-0.5, 3.2, 75):
        h = 1e-6
        slope = (LAW.potential(d + h) - LAW.potential(d - h)) / (2 * h)
        assert LAW.magnitude(d) == pytest.approx(-slope, rel=1e-5, abs=1e-6)
    for edge in (LAW.min_clearance, LAW.sensing_range):
        assert LAW.potential(edge - 1e-9) == pytest.approx(LAW.potential(edge + 1e-9), abs=1e-5)
    # the clearance of a body sliding through a disc is continuous too
    gaps = [body_clearance(0.0, y, 0.0, VEHICLE, Obstacle(0.5, 0.0, 0.4))[0]
            for y in np.linspace(-2.0, 2.0, 401)]
    assert max(abs(np.diff(gaps))) < 0.011


def test_a_body_closing_on_an_obstacle_is_repelled_at_its_anticipated_clearance():
    law = RepulsionParameters(gain=1.0, sensing_range=3.0, min_clearance=0.1, lookahead=0.25)
    front = VEHICLE.wheelbase + VEHICLE.body_overhang
    # dead ahead, the front 1 m from the disc, closing at 2 m/s: d - tau v = 0.5 m
    ahead = Obstacle(front + 1.5, 0.0, 0.5)
    (entry,) = repulsion([ahead], 0.0, 0.0, 0.0, VEHICLE, law, speed=2.0)
    assert entry.clearance == pytest.approx(1.0)
    assert entry.force == pytest.approx((-khatib(0.5, law), 0.0))
    assert entry.potential == pytest.approx(0.5 * (1.0 / 1.0 - 1.0 / 3.0) ** 2)  # the pose's
    # off the front corner, n = (-0.6, -0.8): closing at 0.6 of the speed, d = 0.4 m
    (corner,) = repulsion([Obstacle(front + 0.3, HALF + 0.4, 0.1)], 0.0, 0.0, 0.0, VEHICLE,
                          law, speed=1.0)
    assert corner.force == pytest.approx((-0.6 * khatib(0.4 - 0.25 * 0.6, law),
                                          -0.8 * khatib(0.4 - 0.25 * 0.6, law)))
    # abeam, the clearance does not change as the vehicle drives: the field of the pose
    (side,) = repulsion([Obstacle(0.0, 1.5, 0.5)], 0.0, 0.0, 0.0, VEHICLE, law, speed=2.0)
    assert side.force == pytest.approx((0.0, -khatib(1.5 - 0.5 - HALF, law)))
    # beyond d_0 = 3 m but within d_0 + tau v: a force and no potential
    (early,) = repulsion([Obstacle(front + 3.7, 0.0, 0.5)], 0.0, 0.0, 0.0, VEHICLE, law,
                         speed=2.0)
    assert early.clearance == pytest.approx(3.2)
    assert early.force == pytest.approx((-khatib(2.7, law), 0.0)) and early.potential == 0.0
    assert repulsion([Obstacle(front + 4.0 + 1e-9, 0.0, 0.5)], 0.0, 0.0, 0.0, VEHICLE, law,
                     speed=2.0) == ()
    # tau = 0: the field of the pose alone, whatever the speed
    static = RepulsionParameters(gain=1.0, sensing_range=3.0, min_clearance=0.1, lookahead=0.0)
    assert repulsion([ahead], 0.0, 0.0, 0.0, VEHICLE, static, speed=2.0) == \
        repulsion([ahead], 0.0, 0.0, 0.0, VEHICLE, static)
    assert repulsion([ahead], 0.0, 0.0, 0.0, VEHICLE, static)[0].force == pytest.approx(
        (-khatib(1.0), 0.0))


@pytest.mark.parametrize('kwargs, message', [
    ({'gain': -1.0}, 'gain must be a finite number in [0, 10000], not -1.0'),
    ({'sensing_range': math.inf},
     'sensing_range must be a finite number in [0.001, 100], not inf'),
    ({'min_clearance': 3.0}, 'min_clearance must be below sensing_range'),
    ({'lookahead': -0.5}, 'lookahead must be a finite number in [0, 10], not -0.5')])
def test_bad_repulsion_parameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message.replace('[', r'\[').replace(']', r'\]')):
        RepulsionParameters(**kwargs)


@pytest.mark.parametrize('entries, message', [
    ([{'x': 1.0, 'y': 2.0, 'radius': float('nan')}], r'obstacles\[1\].radius must be a finite'),
    ([{'x': 1.0, 'y': 2.0, 'radius': -1.0}],
     r'obstacles\[1\].radius must be a finite number in \(0, 1e\+06\] m, not -1.0'),
    ([{'x': 1.0, 'y': 2.0}], r"obstacles\[1\]: missing key 'radius'"),
    ([{'x': 1.0, 'y': 2.0, 'radius': 1.0, 'r': 1}], r"obstacles\[1\]: unknown key 'r'"),
    ({'x': 1.0}, 'obstacles must be a list')])
def test_bad_obstacles_are_refused_naming_the_field(entries, message):
    with pytest.raises(ValueError, match=message):
        build_obstacles(entries, 'file.yaml')


def test_an_obstacle_on_a_waypoint_a_start_or_the_leaders_path_is_refused():
    path = load_path(os.path.join(CONFIG, 'trajectories', 'straight.yaml'),
                     VEHICLE.min_turning_radius)
    starts = {'leader': (0.0, 0.0, 0.0), 'f1': (-4.3, 2.5, 0.0)}
    check_course([Obstacle(60.0, 3.4, 1.0)], path, starts, VEHICLE)  # the gate's post
    for obstacle, message in ((Obstacle(150.5, 0.0, 1.0), 'covers waypoint 2'),
                              (Obstacle(-4.0, 2.5, 0.5), 'covers the start of f1'),
                              (Obstacle(70.0, 0.5, 0.5), "on the leader's path at 68.5 m")):
        with pytest.raises(ValueError, match=message):
            check_course([obstacle], path, starts, VEHICLE)


def cfc_run(path, *args):
    """Run cfc-run's main in this process: (exit code, stdout, stderr)."""
    return call_main(run_main, 'cfc-run', path, '--no-progress', *args)


@pytest.mark.parametrize('obstacles, message', [
    ([{'x': 60.0, 'y': 3.4, 'radius': float('inf')}], 'obstacles[1].radius must be a finite'),
    ([{'x': 60.0, 'y': 3.4, 'radius': -1.0}],
     'obstacles[1].radius must be a finite number in (0, 1e+06] m, not -1.0'),
    ([{'x': 150.0, 'y': 0.5, 'radius': 1.0}], 'obstacles[1] covers waypoint 2'),
    ([{'x': 60.0, 'y': 9.0, 'radius': 1.0}, {'x': 0.0, 'y': 0.0, 'radius': 0.5}],
     'obstacles[2] covers waypoint 1'),
    ([{'x': -4.3, 'y': -2.5, 'radius': 0.5}], 'obstacles[1] covers the start of f2')])
def test_an_experiment_with_a_bad_obstacle_is_one_line_and_exit_2(tmp_path, obstacles, message):
    path = experiment_file(tmp_path, obstacles=obstacles)
    code, _, err = cfc_run(path, '--engine', 'direct')
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f'cfc-run: {path}: ') and message in err, err
    assert not os.path.exists(tmp_path / 'run')


def test_an_obstacles_file_is_read_like_the_list(tmp_path):
    listed = load_experiment(os.path.join(CONFIG, 'experiments', 'gate_straight.yaml'))
    (tmp_path / 'posts.yaml').write_text(
        'obstacles:\n' + ''.join(f'  - {{x: {o.x}, y: {o.y}, radius: {o.radius}}}\n'
                                 for o in listed.obstacles))
    path = experiment_file(tmp_path, obstacles=str(tmp_path / 'posts.yaml'))
    assert load_experiment(path).obstacles == listed.obstacles


def direct_metrics(tmp_path, experiment):
    code, _, err = cfc_run(os.path.join(CONFIG, 'experiments', f'{experiment}.yaml'),
                           '--engine', 'direct', '--output', str(tmp_path / experiment))
    assert code == 0, err[-2000:]
    return json.loads((tmp_path / experiment / 'metrics.json').read_text())


# The leader's straight-line profile (cruise 2.5 m/s): the ramp from 0.2 m/s at 0.3 m/s^2
# takes 7.67 s over 10.35 m, then it cruises: at x metres at 7.67 + (x - 10.35) / 2.5 s.
def leader_at(x):
    return (2.5 - 0.2) / 0.3 + (x - (2.5 ** 2 - 0.2 ** 2) / 0.6) / 2.5


def potential(d, law=RepulsionParameters()):
    """SPEC section 9's repulsion potential at clearance d, with the default law."""
    return 0.5 * law.gain * (1.0 / d - 1.0 / law.sensing_range) ** 2


@pytest.mark.system
def test_the_followers_squeeze_through_a_gate_narrower_than_the_formation(tmp_path):
    metrics = direct_metrics(tmp_path, 'gate_straight')
    data = read_run(str(tmp_path / 'gate_straight' / 'bag'))
    gate = load_experiment(os.path.join(CONFIG, 'experiments', 'gate_straight.yaml'))
    posts = sorted(gate.obstacles, key=lambda o: o.y)
    width = posts[1].y - posts[1].radius - (posts[0].y + posts[0].radius)
    across = max(p[1] for p in gate.formation.positions.values()) - min(
        p[1] for p in gate.formation.positions.values()) + VEHICLE.body_width
    assert width < across  # the gate is narrower than the formation
    # No body came within the safety margin of a post (0.34 m without the lookahead, which
    # makes the followers turn before they reach the posts head-on); the closest was a
    # follower (the leader passes 3.4 - 1 - 0.3 = 2.1 m off each post).
    assert SAFETY_MARGIN <= metrics['min_obstacle_clearance'] < 2.1
    assert metrics['min_obstacle_clearance_vehicle'] in ('f1', 'f2')
    # The followers, pushed toward each other by the posts as they pass abreast, are kept
    # the safety margin apart by the vehicles' repulsion (0.34 m without it).
    assert metrics['min_body_clearance'] >= SAFETY_MARGIN
    assert metrics['min_body_clearance_pair'] == ['f1', 'f2']
    assert metrics['vehicle_energy_peak'] > 0.0
    # The repulsion's energy peaks at least at Khatib's potential of that least clearance,
    # and at most at twice it (each follower squeezes past one post).
    least = potential(metrics['min_obstacle_clearance'])
    assert least <= metrics['obstacle_energy_peak'] * (1.0 + 1e-9)
    assert metrics['obstacle_energy_peak'] <= 2.0 * least
    # It acts from when the followers' fronts (4.33 - 1.1 m behind the leader) come within
    # 3 m of a post's edge, 4 m before its centre, at the leader's 59.2 m (27.2 s), until
    # after their reference points have passed x = 60 m, at the leader's 64.3 m (29.3 s).
    passage = metrics['obstacle_passage']
    assert leader_at(60.0) == pytest.approx(27.53, abs=0.01)
    assert leader_at(60.0 - 4.0 - 1.1 + 4.33) - 0.1 <= passage[0] < leader_at(64.33)
    assert leader_at(64.33) < passage[1] < leader_at(64.33) + 5.0
    # ... and the shape came back within the settling band after the gate and held it,
    # before the leader brakes at the path's end (at about 60 s).
    rms = free_length_error_rms(data)
    t = data.energy_t - data.start_time
    back = (t > passage[1]) & (rms <= metrics['recovery_limit'])
    assert back.any() and t[back][0] < passage[1] + 30.0
    assert metrics['recovery_time'] is not None
    assert t[back][0] <= passage[1] + metrics['recovery_time'] + 1e-9


@pytest.mark.system
def test_a_follower_is_kept_off_an_obstacle_beside_a_corner(tmp_path):
    metrics = direct_metrics(tmp_path, 'corner_racetrack')
    assert SAFETY_MARGIN <= metrics['min_obstacle_clearance'] < 3.0  # 0.37 m without tau
    assert metrics['min_obstacle_clearance_vehicle'] == 'f2'  # the outer follower
    # f2 alone comes within range: the peak energy is the potential at its least clearance.
    assert metrics['obstacle_energy_peak'] == pytest.approx(
        potential(metrics['min_obstacle_clearance']), rel=1e-6)
    assert metrics['leader_done'] is True


# Obstacles that appear and vanish, and sets that apply from their stamps.

def test_the_sets_in_force_change_where_an_obstacle_appears_or_vanishes():
    a, b, c = Obstacle(1.0, 1.0, 1.0), Obstacle(2.0, 2.0, 1.0), Obstacle(3.0, 3.0, 1.0)
    timed = build_timed_obstacles([
        {'x': 1.0, 'y': 1.0, 'radius': 1.0},
        {'x': 2.0, 'y': 2.0, 'radius': 1.0, 'appear': 10.0, 'vanish': 20.0},
        {'x': 3.0, 'y': 3.0, 'radius': 1.0, 'appear': 20.0}], 'e.yaml', time_limit=60.0)
    assert obstacle_sets(timed) == ((0.0, (a,)), (10.0, (a, b)), (20.0, (a, c)))
    assert obstacle_sets(()) == ((0.0, ()),)
    # One that vanishes as another appears in its place: one set, not two.
    swap = build_timed_obstacles([
        {'x': 1.0, 'y': 1.0, 'radius': 1.0, 'vanish': 5.0},
        {'x': 1.0, 'y': 1.0, 'radius': 1.0, 'appear': 5.0}], 'e.yaml')
    assert obstacle_sets(swap) == ((0.0, (a,)),)
    assert [o.entry() for o in timed[1:]] == [
        {'x': 2.0, 'y': 2.0, 'radius': 1.0, 'appear': 10.0, 'vanish': 20.0},
        {'x': 3.0, 'y': 3.0, 'radius': 1.0, 'appear': 20.0}]


@pytest.mark.parametrize('extra, message', [
    ({'appear': -1.0}, r'obstacles\[1\].appear must be a finite number >= 0 s'),
    ({'appear': 60.0}, r'obstacles\[1\].appear: 60 s is at or beyond the time limit'),
    ({'appear': 5.0, 'vanish': 5.0}, r'obstacles\[1\].vanish must be a finite number > 5'),
    ({'vanish': float('inf')}, r'obstacles\[1\].vanish must be a finite number'),
    ({'appear': 'soon'}, r'obstacles\[1\].appear must be a finite number'),
    ({'appears': 1.0}, r"obstacles\[1\]: unknown key 'appears'")])
def test_bad_times_of_an_obstacle_are_refused_naming_the_field(extra, message):
    with pytest.raises(ValueError, match=message):
        build_timed_obstacles([{'x': 1.0, 'y': 2.0, 'radius': 1.0, **extra}], 'e.yaml', 60.0)
    # Times are an experiment's: a plain obstacles list (the monitor's file) has none.
    with pytest.raises(ValueError, match='unknown key'):
        build_obstacles([{'x': 1.0, 'y': 2.0, 'radius': 1.0, 'appear': 1.0}], 'o.yaml')


def test_a_set_applies_from_its_stamp_and_one_stamped_before_from_the_next_instant():
    a, b, c = (Obstacle(float(i), 0.0, 1.0) for i in range(3))
    schedule = ObstacleSchedule([a])
    schedule.add([b], 3_000)  # handed out early, in force from 3 us
    assert [schedule.at(t) for t in (0, 1_000, 2_999, 3_000, 4_000)] == \
        [(a,), (a,), (a,), (b,), (b,)]
    # Stamped 0 (or anything up to the latest instant): from the next instant on.
    schedule.add([c], 0)
    assert schedule.at(4_000) == (b,) and schedule.at(4_001) == (c,)
    # Of two sets from the same instant the last added holds.
    schedule.add([a], 9_000)
    schedule.add([b], 9_000)
    assert schedule.at(9_000) == (b,)
    assert schedule.count == 4
    # Before any instant was asked for, None and 0 both mean from the start.
    fresh = ObstacleSchedule()
    fresh.add([a])
    assert fresh.at(0) == (a,)


def test_an_experiment_with_bad_obstacle_times_is_one_line_and_exit_2(tmp_path):
    path = experiment_file(tmp_path, time_limit=30, obstacles=[
        {'x': 60.0, 'y': 0.0, 'radius': 1.0, 'appear': 30.0}])
    code, _, err = cfc_run(path, '--engine', 'direct')
    assert code == 2, err
    assert err == (f'cfc-run: {path}: obstacles[1].appear: 30 s is at or beyond the time '
                   f'limit (30 s)\n')
    assert not os.path.exists(tmp_path / 'run')


@pytest.mark.system
def test_an_obstacle_published_on_the_leaders_path_stops_the_formation_short(tmp_path):
    # config/experiments/obstacle_on_path_straight.yaml: a disc on the leader's path from
    # 25 s to 45 s, 14 m ahead of its body when it appears (the leader at cruise).
    metrics = direct_metrics(tmp_path, 'obstacle_on_path_straight')
    data = read_run(str(tmp_path / 'obstacle_on_path_straight' / 'bag'))
    obstacle = Obstacle(68.0, 0.0, 1.0)
    assert data.obstacles == (obstacle,)
    assert [(round(t, 3), s) for t, s in data.obstacle_sets] == [
        (0.0, ()), (25.0, (obstacle,)), (45.0, ())]
    # Nobody came within the margin of it while it was there (the leader kept 0.5 m
    # and one 0.1 m sample: `cfc_core.yielding`), however close they came afterwards.
    assert metrics['min_obstacle_clearance_vehicle'] == 'leader'
    assert SAFETY_MARGIN + 0.1 - 0.01 <= metrics['min_obstacle_clearance'] <= 0.7
    assert 25.0 < metrics['min_obstacle_clearance_time'] <= 45.0
    # While it was there the leader stood still for a while, short of it ...
    leader = data.poses['leader']
    t = leader[:, 0] - data.start_time
    front = leader[:, 1] + VEHICLE.wheelbase + VEHICLE.body_overhang
    assert np.max(front[t <= 45.0]) <= obstacle.x - obstacle.radius - SAFETY_MARGIN
    still = (t > 25.0) & (t <= 45.0) & (np.abs(np.gradient(leader[:, 1], t)) < 1e-6)
    assert still.sum() * 0.01 > 5.0
    # ... and once it was gone drove through its place to the end of the line.
    assert metrics['leader_done_time'] is not None and metrics['leader_done_time'] > 45.0
    assert front[-1] > 140.0
    assert metrics['min_body_clearance'] >= SAFETY_MARGIN
