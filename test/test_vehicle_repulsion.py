"""The followers' repulsion from the other vehicles' bodies (cfc_core.vehicle_repulsion)."""

from dataclasses import replace
import math

from cfc_core.body import body_corners, clearance
from cfc_core.controller import ControllerGains
from cfc_core.follower_core import FollowerCore
from cfc_core.formation import build_formation, load_formation
from cfc_core.formation_change import blend
from cfc_core.monitor_core import MonitorCore
from cfc_core.obstacles import RepulsionParameters
from cfc_core.parameters import VehicleParameters
from cfc_core.vehicle_repulsion import (DEFAULT_VEHICLE_REPULSION, vehicle_energy,
                                        vehicle_repulsion)
import numpy as np
import pytest
from test_system import CONFIG

VEHICLE = VehicleParameters()  # wheelbase 1 m, width 0.6 m, overhang 0.1 m
FIELD = RepulsionParameters(gain=2.0, sensing_range=2.0, min_clearance=0.1)
WEDGE = load_formation(f'{CONFIG}/formations/wedge3.yaml')


def test_side_by_side_bodies_push_apart_with_the_field_of_their_clearance():
    # f2 1.5 m to the right of f1, both heading along x: bodies 0.9 m apart.
    poses = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -1.5, 0.0)}
    (entry,) = vehicle_repulsion('f1', poses, VEHICLE, FIELD)
    d = 1.5 - 0.6
    magnitude = 2.0 * (1.0 / d - 1.0 / 2.0) / d ** 2
    assert entry.vehicle == 'f2' and entry.clearance == pytest.approx(d, abs=1e-12)
    assert entry.force == pytest.approx((0.0, magnitude), abs=1e-12)  # f1 pushed left
    assert entry.potential == pytest.approx(0.5 * 2.0 * (1.0 / d - 0.5) ** 2, abs=1e-12)


def test_beyond_the_range_and_with_no_gain_nothing_acts():
    near = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -1.5, 0.0)}
    far = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -2.6 - 1e-9, 0.0)}  # bodies 2 m apart
    assert vehicle_repulsion('f1', far, VEHICLE, FIELD) == ()
    assert vehicle_energy(far, ['f1', 'f2'], VEHICLE, FIELD) == 0.0
    off = replace(FIELD, gain=0.0)
    assert vehicle_repulsion('f1', near, VEHICLE, off) == ()
    assert vehicle_energy(near, ['f1', 'f2'], VEHICLE, off) == 0.0


def test_overlapping_bodies_get_the_capped_finite_push_out():
    poses = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -0.5, 0.0)}  # overlapping by 0.1 m
    (entry,) = vehicle_repulsion('f1', poses, VEHICLE, FIELD)
    assert entry.clearance == pytest.approx(-0.1, abs=1e-12)
    assert entry.force == pytest.approx((0.0, FIELD.magnitude(FIELD.min_clearance)),
                                        abs=1e-9)
    assert math.isfinite(entry.potential) and entry.potential > FIELD.potential(0.1)


def test_closing_vehicles_are_repelled_at_their_anticipated_clearance():
    law = replace(FIELD, lookahead=0.5)
    poses = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -1.5, 0.0)}  # bodies 0.9 m apart
    # f1 drifts right toward f2 at 0.4 m/s: the force of 0.9 - 0.5 * 0.4 = 0.7 m
    (entry,) = vehicle_repulsion('f1', poses, VEHICLE, law,
                                 {'f1': (2.0, -0.4), 'f2': (0.0, 0.0)})
    assert entry.clearance == pytest.approx(0.9, abs=1e-12)
    assert entry.force == pytest.approx((0.0, 2.0 * (1.0 / 0.7 - 0.5) / 0.7 ** 2), abs=1e-12)
    assert entry.potential == pytest.approx(law.potential(0.9), abs=1e-12)  # the poses'
    # moving together, or apart: the field of the poses alone
    static = vehicle_repulsion('f1', poses, VEHICLE, law)
    assert vehicle_repulsion('f1', poses, VEHICLE, law,
                             {'f1': (2.0, -0.4), 'f2': (2.0, -0.4)}) == static
    assert vehicle_repulsion('f1', poses, VEHICLE, law, {'f1': (0.0, 1.0)}) == static
    # f2 beyond the range (bodies 2.5 m apart) coming at 2 m/s: the force of 1.5 m
    far = {'f1': (0.0, 0.0, 0.0), 'f2': (0.0, -3.1, 0.0)}
    (entry,) = vehicle_repulsion('f1', far, VEHICLE, law, {'f1': (0.0, 0.0), 'f2': (0.0, 2.0)})
    assert entry.clearance == pytest.approx(2.5, abs=1e-12)
    assert entry.force == pytest.approx((0.0, law.magnitude(1.5)), abs=1e-12)
    assert entry.potential == 0.0
    assert vehicle_repulsion('f1', far, VEHICLE, law) == ()


def test_the_force_is_minus_the_gradient_of_the_pairs_potential():
    """F_i = -grad_i U(d_ij), by central differences of the energy (an independent path)."""
    rng = np.random.default_rng(3)
    checked = 0
    h = 1e-6
    for _ in range(300):
        poses = {'leader': (0.0, 0.0, rng.uniform(-math.pi, math.pi)),
                 'f1': (*rng.uniform(-3.0, 3.0, 2), rng.uniform(-math.pi, math.pi))}
        forces = vehicle_repulsion('f1', poses, VEHICLE, FIELD)
        if not forces or forces[0].clearance < FIELD.min_clearance + 1e-3:
            continue  # the capped part's force is its value at d_min, not a gradient
        x, y, yaw = poses['f1']
        gradient = []
        for ex, ey in ((1.0, 0.0), (0.0, 1.0)):
            up = vehicle_energy({**poses, 'f1': (x + ex * h, y + ey * h, yaw)}, ['f1'],
                                VEHICLE, FIELD)
            down = vehicle_energy({**poses, 'f1': (x - ex * h, y - ey * h, yaw)}, ['f1'],
                                  VEHICLE, FIELD)
            gradient.append((up - down) / (2.0 * h))
        assert forces[0].force == pytest.approx([-g for g in gradient], rel=1e-4, abs=1e-6)
        checked += 1
    assert checked > 30


def test_the_energy_counts_each_pair_with_a_follower_once():
    # Three bodies in a row 1 m apart (gaps 1.0 - 0.6 = 0.4 m): leader-f1, f1-f2 in range;
    # leader-f2 (gap 1.4 m) too.
    poses = {'leader': (0.0, 0.0, 0.0), 'f1': (0.0, -1.0, 0.0), 'f2': (0.0, -2.0, 0.0)}
    expected = FIELD.potential(0.4) * 2 + FIELD.potential(1.4)
    assert vehicle_energy(poses, ['f1', 'f2'], VEHICLE, FIELD) == pytest.approx(expected,
                                                                                rel=1e-12)
    # Only the followers' own entries, each pair once: f1's two plus f2's pair with the
    # leader.
    total = sum(e.potential for e in vehicle_repulsion('f1', poses, VEHICLE, FIELD)) + sum(
        e.potential for e in vehicle_repulsion('f2', poses, VEHICLE, FIELD)
        if e.vehicle == 'leader')
    assert total == pytest.approx(expected, rel=1e-12)
    # The clearances are the analysis's (cfc_core.body.clearance on the corners).
    for entry in vehicle_repulsion('f2', poses, VEHICLE, FIELD):
        assert entry.clearance == pytest.approx(float(clearance(
            body_corners(*poses['f2'], VEHICLE), body_corners(*poses[entry.vehicle],
                                                              VEHICLE))), abs=1e-12)


def test_the_defaults_act_only_closer_than_the_seeds_spacing():
    # The wedge's desired places, leader heading along x: every pair's bodies farther
    # apart than the sensing range, so the seed's experiments are unchanged.
    places = WEDGE.world_positions(0.0, 0.0, 0.0)
    poses = {name: (*place, 0.0) for name, place in places.items()}
    assert WEDGE.vehicle_repulsion == DEFAULT_VEHICLE_REPULSION
    gaps = [float(clearance(body_corners(*poses[a], VEHICLE), body_corners(*poses[b], VEHICLE)))
            for a, b in (('leader', 'f1'), ('leader', 'f2'), ('f1', 'f2'))]
    assert min(gaps) > DEFAULT_VEHICLE_REPULSION.sensing_range
    assert vehicle_energy(poses, WEDGE.followers, VEHICLE, DEFAULT_VEHICLE_REPULSION) == 0.0


def test_a_follower_tracks_every_vehicle_and_is_pushed_off_a_close_one():
    # A 5-robot wedge: f3's neighbours are f1 and f4; f2 and the leader (through its
    # heading) are tracked too: f2 only for the repulsion.
    wedge5 = load_formation(f'{CONFIG}/formations/wedge5.yaml')
    core = FollowerCore(wedge5, 'f3', VEHICLE, ControllerGains())
    assert set(core.watched) == {'f1', 'f4', 'leader'} and core.nearby == ('f2',)
    places = wedge5.world_positions(0.0, 0.0, 0.0)
    for name, (x, y) in places.items():
        if name == 'f2':  # f2 1 m beside f3's desired place, on f3's right
            x, y = places['f3'][0], places['f3'][1] - 1.0
        core.take_state(name, 0, x, y, 0.0, 0.0)
    assert core.ready(0)
    step = core.update(0)
    (entry,) = step.forces.vehicles
    assert entry.vehicle == 'f2' and entry.clearance == pytest.approx(0.4, abs=1e-12)
    magnitude = DEFAULT_VEHICLE_REPULSION.magnitude(0.4)
    assert entry.force == pytest.approx((0.0, magnitude), abs=1e-9)
    # f3 stands at its place: the springs pull nowhere, the resultant is the push.
    assert step.forces.resultant == pytest.approx((0.0, magnitude), abs=1e-9)


def test_a_silent_nearby_vehicle_does_not_make_the_follower_brake():
    wedge5 = load_formation(f'{CONFIG}/formations/wedge5.yaml')
    core = FollowerCore(wedge5, 'f3', VEHICLE, ControllerGains())
    places = wedge5.world_positions(0.0, 0.0, 0.0)
    now = 10_000_000_000
    for name, (x, y) in places.items():
        receipt = now - (2_000_000_000 if name == 'f2' else 0)  # f2 silent for 2 s
        core.take_state(name, now, x, y, 0.0, 0.0, receipt_ns=receipt)
    assert core.stale_neighbours(now) == ()
    assert core.update(now, now_ns=now).forces is not None  # following, not braking


def test_the_monitor_publishes_the_vehicles_potential_apart():
    monitor = MonitorCore(WEDGE, 0.0, VEHICLE)
    poses = {'leader': (0.0, 0.0, 0.0), 'f1': (-4.33, 2.5, 0.0), 'f2': (-4.33, 1.5, 0.0)}
    for name, (x, y, yaw) in poses.items():
        monitor.take_state(name, 0, x, y, yaw, 0.0)
    step = monitor.poll(gated=True)
    expected = vehicle_energy(poses, WEDGE.followers, VEHICLE, DEFAULT_VEHICLE_REPULSION)
    assert expected == pytest.approx(DEFAULT_VEHICLE_REPULSION.potential(0.4), rel=1e-12)
    assert step.energy.vehicle_energy == pytest.approx(expected, rel=1e-12)
    # ... not in eq. 4-42's sum: the linear springs' energy alone.
    assert step.energy.potential_energy == pytest.approx(
        sum(edge.potential_energy for edge in step.energy.edges), rel=1e-12)


def test_the_parameters_are_formation_keys_and_live_constants():
    document = {'leader': 'leader', 'positions': {'leader': [0, 0], 'f1': [-5, 0]},
                'edges': [{'vehicles': ['f1', 'leader'], 'k': 1.0}]}
    assert build_formation(document).vehicle_repulsion == DEFAULT_VEHICLE_REPULSION
    # a key left out keeps the vehicles' default, not the obstacles'
    built = build_formation({**document, 'vehicle_repulsion': {'gain': 2}})
    assert built.vehicle_repulsion == replace(DEFAULT_VEHICLE_REPULSION, gain=2.0)
    constants = built.constants()
    assert constants['formation.vehicle_repulsion.gain'][0] == 2.0
    assert constants['formation.vehicle_repulsion.sensing_range'][2] == (1e-3, 100.0)
    live = built.with_constants({'formation.vehicle_repulsion.sensing_range': 3.0})
    assert live.vehicle_repulsion.sensing_range == 3.0 and live.vehicle_repulsion.gain == 2.0
    with pytest.raises(ValueError, match=r'^formation.vehicle_repulsion.min_clearance must be '
                                         r'below sensing_range \(2\), not 5$'):
        built.with_constants({'formation.vehicle_repulsion.min_clearance': 5.0})
    with pytest.raises(ValueError, match='not a constant'):
        built.with_constants({'formation.vehicle_repulsion.reach': 1.0})


@pytest.mark.parametrize('value, message', [
    ({'gain': -1.0}, 'f.yaml: vehicle_repulsion.gain must be a finite number in [0, 10000], '
                     'not -1.0'),
    ({'gain': float('nan')}, 'f.yaml: vehicle_repulsion.gain must be a finite number'),
    ({'sensing_range': 'far'}, 'f.yaml: vehicle_repulsion.sensing_range must be a finite '
                               "number in [0.001, 100], not 'far'"),
    ({'range': 1.0}, "f.yaml: vehicle_repulsion: unknown key 'range'"),
    ([1.0], 'f.yaml: vehicle_repulsion: expected a mapping, not list'),
])
def test_bad_parameters_are_refused_naming_the_file_and_field(value, message):
    document = {'leader': 'leader', 'positions': {'leader': [0, 0], 'f1': [-5, 0]},
                'edges': [{'vehicles': ['f1', 'leader'], 'k': 1.0}],
                'vehicle_repulsion': value}
    with pytest.raises(ValueError) as error:
        build_formation(document, 'f.yaml')
    assert str(error.value).startswith(message) and '\n' not in str(error.value)


def test_every_follower_reads_every_vehicle_and_each_vehicle_waits_for_them_all():
    # A vehicle's first state waits for every reader of its odometry (wait_for_readers):
    # with the repulsion on, every follower reads every vehicle, so each counts them all;
    # without it, only the followers that watch it (its neighbours, and all for the leader).
    from cfc_common.topics import odometry_readers
    wedge5 = load_formation(f'{CONFIG}/formations/wedge5.yaml')
    followers = [f'/{name}/follower' for name in wedge5.followers]
    for vehicle in wedge5.vehicles:
        controller = '/leader/leader' if vehicle == 'leader' else f'/{vehicle}/follower'
        assert odometry_readers(wedge5)[vehicle] == sorted(
            {'/cfc_recorder', '/formation_monitor', controller, *followers})
    off = replace(wedge5, vehicle_repulsion=RepulsionParameters(gain=0.0))
    # f3's neighbours are f1 and f4: f2 does not read it then.
    assert odometry_readers(off)['f3'] == ['/cfc_recorder', '/f1/follower', '/f3/follower',
                                           '/f4/follower', '/formation_monitor']
    # with pacing the leader reads every follower (and only them) too
    paced = odometry_readers(off, paced=True)
    assert [v for v in off.vehicles if '/leader/leader' in paced[v]] == ['leader', *off.followers]
    assert FollowerCore(off, 'f2', VEHICLE, ControllerGains()).nearby == ()


@pytest.mark.system
def test_followers_whose_paths_cross_in_a_change_keep_their_bodies_apart(tmp_path):
    from cfc_analysis.claims import SAFETY_MARGIN
    from cfc_bringup.experiment import load_experiment
    from test_obstacles import direct_metrics
    experiment = load_experiment(f'{CONFIG}/experiments/crossing_change_straight.yaml')
    (change,) = experiment.changes
    # The paths do cross: halfway through the morph the followers' desired places are in
    # line, their bodies closer than the safety margin (1.5 m - 1.2 m = 0.3 m).
    halfway = blend(experiment.formation, change.formation, 0.5).world_positions(
        0.0, 0.0, 0.0)
    gap = float(clearance(body_corners(*halfway['f1'], 0.0, VEHICLE),
                          body_corners(*halfway['f2'], 0.0, VEHICLE)))
    assert gap == pytest.approx(0.3, abs=1e-9) and gap < SAFETY_MARGIN
    metrics = direct_metrics(tmp_path, 'crossing_change_straight')
    # Measured: 1.21 m with the repulsion, -0.02 m (touching) without it.
    assert metrics['min_body_clearance'] >= SAFETY_MARGIN
    assert metrics['min_body_clearance_pair'] == ['f1', 'f2']
    assert 15.0 < metrics['min_body_clearance_time'] < 25.0  # during the change
    assert metrics['vehicle_energy_peak'] > 0.0
    assert metrics['changes'][0]['formation'] == 'wedge3_crossed'


def test_the_direct_engines_reach_filter_changes_no_force():
    """Many vehicles: the pairs found once per step give the cores what every pair would."""
    from cfc_core.engine import EngineSettings, FormationEngine, REACH_FILTER_FROM
    from cfc_core.formation import generate_formation
    from cfc_core.path import generate_path
    from cfc_core.tracking import SpeedLimits
    # 16 vehicles 2.5 m apart in ranks, started 0.5 m off their places: some pairs start
    # inside the 2 m sensing range, the ranks far apart are out of every reach.
    formation = build_formation(generate_formation('wedge', 16, follow_distance=2.5))
    assert len(formation.vehicles) >= REACH_FILTER_FROM
    path = generate_path([(0.0, 0.0), (200.0, 0.0)], VEHICLE.min_turning_radius)
    rng = np.random.default_rng(3)
    poses = {name: (x + rng.uniform(-0.5, 0.5), y + rng.uniform(-0.5, 0.5),
                    rng.uniform(-0.2, 0.2))
             for name, (x, y) in formation.world_positions(0.0, 0.0, 0.0).items()}
    settings = EngineSettings(formation=formation, path=path, vehicle=VEHICLE,
                              initial_poses=poses, speed_limits=SpeedLimits(cruise_speed=3.0))
    filtered, every = FormationEngine(settings), FormationEngine(settings)
    every._repulsions = None  # every follower measures every other vehicle
    found = []  # what the filter gave the followers at each step
    within_reach = filtered._within_reach
    filtered._within_reach = lambda *args: found.append(within_reach(*args)) or found[-1]
    acted = potential = 0
    for _ in range(400):
        a, b = filtered.step(), every.step()
        for name in formation.followers:
            x, y = a.followers[name], b.followers[name]
            assert (x.throttle_force, x.steering_angle) == (y.throttle_force, y.steering_angle)
            assert x.forces.vehicles == y.forces.vehicles
            acted += bool(x.forces.vehicles)
        assert a.vehicles == b.vehicles
        assert a.monitor.energy == b.monitor.energy  # the monitor's repulsion potential too
        potential += a.monitor.energy.vehicle_energy > 0.0
    kept = [len(names) - 1 for sets in found for names in sets.values()]  # not itself
    print(f'{acted} follower steps repelled; of 15 others, {min(kept)} to {max(kept)} '
          f'kept, {np.mean(kept):.1f} on average')
    # The filter had pairs to keep and pairs to leave out.
    assert len(found) == 400 and acted > 100 and potential > 100 and 0 < np.mean(kept) < 10
