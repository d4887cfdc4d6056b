"""The follower controller, alone and in the closed loop of the direct engine (no DDS)."""

import math
import os
import re

from cfc_core.controller import ControllerGains, FollowerController
from cfc_core.energy import orientation_error, ORIENTATION_HELD, ORIENTATION_ROTATED
from cfc_core.engine import EngineSettings, FormationEngine
from cfc_core.formation import build_formation, generate_formation, load_formation
from cfc_core.parameters import VehicleParameters
from cfc_core.path import generate_path
from cfc_core.tracking import SpeedLimits
import numpy as np
import pytest

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
VEHICLE = VehicleParameters()
DT = 0.01


def controller(**gains):
    return FollowerController(ControllerGains(**gains), VEHICLE)


def test_at_rest_with_no_force_nothing_happens():
    output = controller().update(np.zeros(2), heading=0.3, speed=0.0, dt=DT)
    assert output.throttle_force == 0.0
    assert output.steering_angle == 0.0
    assert output.desired_speed == 0.0
    assert output.desired_heading == 0.3


def test_proportional_part_known_value():
    output = controller(force_gain=0.5, force_integral_gain=0.0).update(
        np.array([2.0, 0.0]), heading=0.0, speed=0.0, dt=DT)
    assert output.desired_speed == pytest.approx(1.0)
    # Inner loop: friction feed-forward k_d m v_d plus 150 N s/m (v_d - V), clamped to 50 N.
    assert output.throttle_force == pytest.approx(min(0.2 * 75.0 * 1.0 + 150.0 * 1.0, 50.0))


def test_integral_carries_the_speed_once_the_force_is_gone():
    control = controller(force_gain=0.7, force_integral_gain=0.25)
    for _ in range(400):  # 4 s of a 1 N forward force
        control.update(np.array([1.0, 0.0]), heading=0.0, speed=1.0, dt=DT)
    output = control.update(np.zeros(2), heading=0.0, speed=1.0, dt=DT)
    assert output.desired_speed == pytest.approx(0.25 * 4.0, rel=1e-9)
    assert output.desired_heading == pytest.approx(0.0)


def test_desired_speed_is_clamped_and_the_integral_does_not_wind_up():
    control = controller(max_desired_speed=3.0)
    for _ in range(3000):  # a huge force for 30 s
        output = control.update(np.array([100.0, 0.0]), heading=0.0, speed=3.0, dt=DT)
        assert np.hypot(*output.desired_velocity) <= 3.0 + 1e-12
    assert output.velocity_saturated
    assert output.desired_speed == pytest.approx(3.0)
    # Conditional integration: k_p F alone was over the limit from the first step, so
    # the integral never grew; without the force nothing is carried.
    assert control.integral == (0.0, 0.0)
    output = control.update(np.zeros(2), heading=0.0, speed=3.0, dt=DT)
    assert output.desired_speed == 0.0
    # A reversed force brings it down at once: no stored excess to unwind. After 1 s of
    # -1 N: v_d = 0.7 (-1) + 0.25 (-1 N s) = -0.95 m/s, straight behind: speed 0.
    for _ in range(100):
        output = control.update(np.array([-1.0, 0.0]), heading=0.0, speed=3.0, dt=DT)
    assert control.integral == pytest.approx((-1.0, 0.0))
    assert output.desired_velocity == pytest.approx((-0.95, 0.0))
    assert output.desired_speed == 0.0


@pytest.mark.parametrize('side', [1.0, -1.0])
def test_steering_turns_toward_a_lateral_force_and_is_clamped(side):
    control = controller()
    small = control.update(np.array([1.0, side * 0.1]), heading=0.0, speed=2.0, dt=DT)
    assert math.copysign(1.0, small.steering_angle) == side
    # v_d = (k_p + k_i dt) F points along F; k_h = 1.
    assert small.steering_angle == pytest.approx(side * math.atan2(0.1, 1.0), rel=1e-12)
    big = controller().update(np.array([0.0, side * 5.0]), heading=0.0, speed=2.0, dt=DT)
    assert big.steering_angle == pytest.approx(side * VEHICLE.max_steering_angle)
    assert big.steering_saturated


def test_no_lateral_windup_while_steering_is_saturated():
    control = controller()
    for _ in range(500):
        output = control.update(np.array([0.2, 3.0]), heading=0.0, speed=2.0, dt=DT)
    assert output.steering_saturated
    # The integral grew along the heading only, after the first step (the steering was not
    # yet at its limit then): 3 N for one step sideways.
    assert control.integral[1] == pytest.approx(3.0 * DT, rel=1e-12)
    assert control.integral[0] == pytest.approx(0.2 * 5.0, rel=1e-6)


def test_force_behind_a_moving_vehicle_means_slow_down_not_turn_around():
    output = controller().update(np.array([-2.0, 0.0]), heading=0.0, speed=2.0, dt=DT)
    assert output.desired_speed == 0.0
    # The speed loop asks 150 N s/m (0 - 2 m/s), clamped to the brake's -50 N.
    assert output.throttle_force == -VEHICLE.max_throttle_force


def test_no_steering_chatter_when_the_force_is_near_zero():
    rng = np.random.default_rng(3)
    control = controller()
    steering = [control.update(rng.normal(0.0, 0.01, 2), heading=1.0, speed=0.0, dt=DT)
                .steering_angle for _ in range(500)]
    assert max(abs(s) for s in steering) == 0.0


@pytest.mark.parametrize('field, value, message', [
    ('force_gain', -1.0, 'force_gain must be a finite number in [0, 100], not -1.0'),
    ('heading_gain', math.nan, 'heading_gain must be a finite number in [1e-06, 100], not nan'),
    ('max_desired_speed', 0.0, 'max_desired_speed must be a finite number in [1e-06, 100]'),
])
def test_bad_gains_are_refused(field, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        ControllerGains(**{field: value})


class EngineRun:
    """What the cores of a direct-engine run output: times [s], states, energies."""

    def __init__(self, formation, seconds, cruise_speed=2.0, offsets=None, damping=True):
        # A straight road long enough for the run, the leader on the cores' own laws.
        path = generate_path([(0.0, 0.0), (cruise_speed * seconds + 50.0, 0.0)],
                             VEHICLE.min_turning_radius)
        places = formation.world_positions(0.0, 0.0, 0.0)
        offsets = offsets or {}
        poses = {name: (x + offsets.get(name, (0.0, 0.0))[0],
                        y + offsets.get(name, (0.0, 0.0))[1], 0.0)
                 for name, (x, y) in places.items()}
        engine = FormationEngine(EngineSettings(
            formation=formation, path=path, vehicle=VEHICLE, initial_poses=poses,
            damping=damping, speed_limits=SpeedLimits(cruise_speed=cruise_speed)))
        self.times, self.free_length_errors = [], []
        self.states = {name: [] for name in formation.vehicles}
        for _ in range(int(round(seconds / DT)) + 1):
            step = engine.step()
            self.times.append(step.t_ns * 1e-9)
            for name, sample in step.vehicles.items():
                self.states[name].append((sample.x, sample.y, sample.yaw, sample.speed))
            self.free_length_errors.append(
                [edge.free_length_error for edge in step.monitor.energy.edges])

    def array(self, name):
        return np.array(self.states[name])


def min_separation(run, formation):
    names = formation.vehicles
    return min(np.min(np.hypot(*(run.array(a)[:, :2] - run.array(b)[:, :2]).T))
               for i, a in enumerate(names) for b in names[i + 1:])


@pytest.mark.parametrize('damping', [False, True])
def test_three_robot_wedge_on_a_straight_line_holds_formation(damping):
    formation = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
    offsets = {'f1': (0.4, -0.3), 'f2': (-0.5, 0.3)}
    run = EngineRun(formation, 60.0, cruise_speed=2.5, offsets=offsets, damping=damping)
    errors = np.array(run.free_length_errors)
    settled = np.array(run.times) >= 30.0
    rms = float(np.sqrt(np.mean(errors[settled] ** 2)))
    separation = min_separation(run, formation)
    print(f'wedge3 straight, damping={damping}: RMS free-length error after 30 s '
          f'{rms:.4f} m, min separation {separation:.2f} m')
    # It did start out of formation: f1 at (-3.930, 2.2), f2 at (-4.830, -2.2), the
    # leader at the origin; DL the lengths of the file's places, (-4.330127, +-2.5).
    f1, f2 = (-4.330127 + 0.4, 2.5 - 0.3), (-4.330127 - 0.5, -2.5 + 0.3)
    to_leader = math.hypot(4.330127, 2.5)
    expected = [to_leader - math.hypot(*f1), to_leader - math.hypot(*f2),
                5.0 - math.dist(f1, f2)]
    assert expected == pytest.approx([0.496, -0.308, 0.509], abs=1e-3)
    assert errors[0] == pytest.approx(expected, abs=1e-9)
    assert rms <= 0.02  # about 0.005 m either way
    assert separation >= 4.0  # the closest pair starts 4.49 m apart, its place is 5 m
    for name in formation.followers:
        assert run.array(name)[-1, 3] == pytest.approx(2.5, abs=0.05)


def rotated_offsets(formation, angle):
    offsets = {}
    for name, (x, y) in formation.positions.items():
        if name != formation.leader:
            offsets[name] = (math.cos(angle) * x - math.sin(angle) * y - x,
                             math.sin(angle) * x + math.cos(angle) * y - y)
    return offsets


def orientation_errors(run, formation):
    steps = range(0, len(run.times), 100)
    return np.degrees([orientation_error(
        formation, {n: run.array(n)[k, :2] for n in formation.vehicles},
        run.array(formation.leader)[k, 2]) for k in steps])


def test_without_torsional_springs_the_shape_rotates_about_the_leader():
    start = math.radians(25.0)
    free = build_formation(generate_formation('wedge', 3, torsional_constant=0.0))
    held = build_formation(generate_formation('wedge', 3))
    # 60 s: without the torsional spring the shape passes a quarter turn at about 34 s.
    free_run = EngineRun(free, 60.0, offsets=rotated_offsets(free, start))
    held_run = EngineRun(held, 60.0, offsets=rotated_offsets(held, start))
    free_errors = np.abs(orientation_errors(free_run, free))
    held_errors = np.abs(orientation_errors(held_run, held))
    print(f'orientation error: k_t = 0 reaches {free_errors.max():.1f} deg; '
          f'k_t = 3 after 40 s at most {held_errors[40:].max():.1f} deg')
    assert free_errors.max() > math.degrees(ORIENTATION_ROTATED)
    assert held_errors[40:].max() < math.degrees(ORIENTATION_HELD)
    # Either way the linear springs keep the distances.
    for run in (free_run, held_run):
        assert np.abs(np.array(run.free_length_errors)[3000:]).max() < 0.5


def test_shared_tracks_give_each_core_what_its_own_tracks_would_drops_counted():
    """Shared tracks (one update per vehicle, then `took_state` per core) = `take_state`."""
    from cfc_core.follower_core import FollowerCore
    from cfc_core.pose_track import PoseTrack
    from cfc_core.timebase import seconds
    formation = load_formation(os.path.join(CONFIG, 'formations', 'wedge5.yaml'))
    own = {name: FollowerCore(formation, name, VEHICLE, ControllerGains())
           for name in formation.followers}
    tracks = {name: PoseTrack() for name in formation.vehicles}
    shared = {name: FollowerCore(formation, name, VEHICLE, ControllerGains(),
                                 shared_tracks=tracks) for name in formation.followers}
    places = {name: (-6.0 * i, 3.0 * (i % 3 - 1)) for i, name in enumerate(formation.vehicles)}
    for step in range(40):
        t_ns = step * 10_000_000
        states = {name: (x + 0.025 * step, y, 0.01 * step, 2.5)
                  for name, (x, y) in places.items()}
        if step in (7, 8):
            states['f2'] = (math.nan, 0.0, 0.0, 2.5)  # dropped by every follower
        for core in own.values():
            for name in core.tracks:
                core.take_state(name, t_ns, *states[name], receipt_ns=t_ns)
        taken = {name: track.update(seconds(t_ns), *states[name])
                 for name, track in tracks.items()}
        for core in shared.values():
            for name in core.tracks:
                core.took_state(name, taken[name], states[name][3], receipt_ns=t_ns)
        for name in formation.followers:  # in real time: the latest states, not gated
            a, b = own[name].update(t_ns, t_ns), shared[name].update(t_ns, t_ns)
            assert (a.throttle_force, a.steering_angle, a.dropped_poses) == (
                b.throttle_force, b.steering_angle, b.dropped_poses), (step, name)
    assert own['f1'].dropped_poses == shared['f1'].dropped_poses == 2
    assert own['f2'].dropped_poses == shared['f2'].dropped_poses == 2  # its own state


def test_a_vehicle_state_the_followers_drop_ends_the_direct_engine_saying_why():
    formation = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))
    path = generate_path([(0.0, 0.0), (100.0, 0.0)], VEHICLE.min_turning_radius)
    engine = FormationEngine(EngineSettings(
        formation=formation, path=path, vehicle=VEHICLE,
        initial_poses={name: (x, y, 0.0) for name, (x, y)
                       in formation.world_positions(0.0, 0.0, 0.0).items()}))
    for _ in range(3):
        engine.step()
    engine.vehicles['f2'].state[0] = math.inf  # its x, as a broken integration would
    with pytest.raises(ValueError, match=r'^the state of f2 at 0\.03 s is not a vehicle\'s '
                       r'\(not finite, or beyond 1e\+06 m\): f2 \(x, y, yaw, speed\) = '
                       r'\(nan, '):  # in map: inf rotated
        engine.step()
