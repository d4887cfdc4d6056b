"""The leader's path tracking: pure pursuit, speed profile, speed loop, closed loop."""

import dataclasses
import math
import os
import re

from cfc_core import model
from cfc_core.parameters import VehicleParameters
from cfc_core.path import generate_path, load_path
from cfc_core.speed_control import SpeedController, SpeedLoopGains
from cfc_core.tracking import (curvature_speed_limit, LeaderController, lookahead_distance,
                               lookahead_point, pure_pursuit_steering, PurePursuitGains,
                               SpeedLimits, SpeedProfile)
import numpy as np
from numpy.testing import assert_allclose
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAJECTORIES = os.path.join(TOP, 'config', 'trajectories')
VEHICLE = VehicleParameters()
R_MIN = VEHICLE.min_turning_radius
DT = 0.01  # [s] the seed's simulator step
CRUISE = 2.5  # [m/s] below the terminal speed 3.33 m/s of the default vehicle
FIGURE_EIGHT = [[0.0, 0.0], [20.0, 0.0], [20.0, 15.0], [10.0, 15.0], [10.0, -10.0],
                [0.0, -10.0], [0.0, 5.0]]


def trajectory(name):
    """Return the path of a waypoint file of config/trajectories."""
    return load_path(os.path.join(TRAJECTORIES, f'{name}.yaml'), R_MIN)


# Pure pursuit.

@pytest.mark.parametrize('speed, expected', [(0.0, 0.6), (1.0, 1.0), (2.5, 1.6), (10.0, 3.0),
                                             (-2.5, 1.6)])
def test_lookahead_grows_with_speed_between_its_bounds(speed, expected):
    assert_allclose(lookahead_distance(speed, PurePursuitGains()), expected, rtol=1e-12)


def test_lookahead_minimum_applies_below_it():
    gains = PurePursuitGains(lookahead_gain=1.0, lookahead_offset=0.0, min_lookahead=2.0,
                             max_lookahead=5.0)
    assert lookahead_distance(0.5, gains) == 2.0
    assert lookahead_distance(3.0, gains) == 3.0


@pytest.mark.parametrize('values, field', [
    ({'lookahead_gain': -0.1}, 'lookahead_gain'),
    ({'lookahead_offset': math.nan}, 'lookahead_offset'),
    ({'min_lookahead': 0.0}, 'min_lookahead'),
    ({'min_lookahead': 2.0, 'max_lookahead': 1.0}, 'max_lookahead'),
    ({'max_lookahead': math.inf}, 'max_lookahead'),
    ({'lookahead_gain': '0.4'}, 'lookahead_gain'),
])
def test_pure_pursuit_gains_are_validated(values, field):
    with pytest.raises(ValueError, match=f'^{field} '):
        PurePursuitGains(**values)


def test_pure_pursuit_target_straight_ahead_gives_no_steering():
    assert pure_pursuit_steering(1.0, 2.0, 0.3, 1.0 + 2.0 * math.cos(0.3),
                                 2.0 + 2.0 * math.sin(0.3), 1.0) == pytest.approx(0.0, abs=1e-15)
    assert pure_pursuit_steering(1.0, 2.0, 0.3, 1.0, 2.0, 1.0) == 0.0  # on the target


@pytest.mark.parametrize('distance', [0.5, 1.0, 4.0])
@pytest.mark.parametrize('side', [1.0, -1.0])
def test_pure_pursuit_abeam_target_gives_the_closed_form(distance, side):
    # alpha = +-90 degrees: curvature 2 / l, phi = atan(2 L / l).
    steering = pure_pursuit_steering(0.0, 0.0, 0.0, 0.0, side * distance, 1.0)
    assert_allclose(steering, side * math.atan(2.0 / distance), rtol=1e-12)


@pytest.mark.parametrize('radius, lookahead', [(R_MIN, 1.6), (5.0, 0.6), (20.0, 3.0)])
@pytest.mark.parametrize('direction', [1.0, -1.0])
def test_pure_pursuit_on_a_circle_steers_exactly_its_curvature(radius, lookahead, direction):
    # The vehicle on a circle about the origin, heading along it; the target is the point
    # `lookahead` further along the circle. The chord law gives phi = atan(L / R).
    angle = 0.4
    x, y = radius * math.cos(angle), radius * math.sin(angle)
    yaw = angle + direction * math.pi / 2.0
    target_angle = angle + direction * lookahead / radius
    steering = pure_pursuit_steering(x, y, yaw, radius * math.cos(target_angle),
                                     radius * math.sin(target_angle), VEHICLE.wheelbase)
    assert_allclose(steering, direction * math.atan(VEHICLE.wheelbase / radius), rtol=1e-12)


def test_lookahead_point_continues_past_the_end_on_the_tangent():
    path = generate_path([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], R_MIN)
    end_x, end_y, end_heading, _ = path.sample(path.length)
    x, y = lookahead_point(path, path.length - 0.5, 2.0)
    assert_allclose((x, y), (end_x + 1.5 * math.cos(end_heading),
                             end_y + 1.5 * math.sin(end_heading)), rtol=0.0, atol=1e-12)
    assert_allclose(lookahead_point(path, 3.0, 2.0), (5.0, 0.0), rtol=0.0, atol=1e-12)


# Speed profile.

def test_speed_profile_ramps_cruises_and_stops_with_the_closed_forms():
    path = trajectory('straight')
    limits = SpeedLimits(cruise_speed=CRUISE)
    profile = SpeedProfile(path, limits, VEHICLE)
    s, speed = profile.arc_lengths, profile.speeds
    ramp = np.sqrt(limits.start_speed ** 2 + 2.0 * limits.max_acceleration * s)
    stop = np.sqrt(2.0 * limits.max_deceleration * (path.length - s))
    rising, falling = ramp < CRUISE, stop < CRUISE
    assert_allclose(speed[rising], ramp[rising], rtol=1e-9)
    assert_allclose(speed[falling], stop[falling], rtol=1e-9, atol=1e-12)
    assert_allclose(speed[~rising & ~falling], CRUISE, rtol=1e-12)
    assert profile.desired_speed(0.0) == limits.start_speed
    assert profile.desired_speed(path.length) == 0.0
    assert profile.desired_speed(path.length + 3.0) == 0.0
    # Vectorised and interpolated between the table's points.
    assert_allclose(profile.desired_speed(np.array([75.0, 150.0])), [CRUISE, 0.0], rtol=1e-12)
    assert_allclose(profile.desired_acceleration(1.0), limits.max_acceleration, rtol=1e-6)
    assert_allclose(profile.desired_acceleration(149.0), -limits.max_deceleration, rtol=1e-6)
    assert profile.desired_acceleration(75.0) == 0.0


@pytest.mark.parametrize('lateral', [0.5, 1.0, 2.0])
def test_speed_profile_bounds_lateral_and_tangential_acceleration(lateral):
    path = trajectory('racetrack')
    limits = SpeedLimits(cruise_speed=CRUISE, max_lateral_acceleration=lateral)
    profile = SpeedProfile(path, limits, VEHICLE)
    s = profile.arc_lengths
    _, _, _, curvature = path.sample(s)
    # Every arc has the minimum turning radius: V^2 / R <= a_lat there.
    in_arc = curvature != 0.0
    assert np.max(profile.speeds[in_arc] ** 2 * np.abs(curvature[in_arc])) \
        <= lateral * (1.0 + 1e-12)
    assert_allclose(np.max(profile.speeds[in_arc]), min(CRUISE, math.sqrt(lateral * R_MIN)),
                    rtol=1e-12)
    # The arcs' speed holds already curvature_preview before each arc.
    for arc_start in path.segment_starts[[hasattr(seg, 'sweep') for seg in path.segments]]:
        before = (s >= arc_start - limits.curvature_preview) & (s <= arc_start)
        assert np.max(profile.speeds[before]) <= math.sqrt(lateral * R_MIN) + 1e-12
    # V dV/ds within [-d_max, a_max], the ceiling never exceeded.
    acceleration = np.diff(profile.speeds ** 2) / (2.0 * np.diff(s))
    assert np.max(acceleration) <= limits.max_acceleration * (1.0 + 1e-9)
    assert np.min(acceleration) >= -limits.max_deceleration * (1.0 + 1e-9)
    assert np.max(profile.speeds) <= CRUISE


def test_curvature_speed_limit_known_values():
    assert_allclose(curvature_speed_limit(1.0 / R_MIN, 1.0), math.sqrt(R_MIN), rtol=1e-15)
    assert_allclose(curvature_speed_limit(-0.5, 2.0), 2.0, rtol=1e-15)
    assert curvature_speed_limit(0.0, 1.0) == math.inf
    assert curvature_speed_limit(1.0, math.inf) == math.inf


def test_speed_profile_with_the_loosest_lateral_bound_ignores_the_arcs():
    path = trajectory('racetrack')  # at 1000 m/s^2 (its range's top) no arc slows it
    profile = SpeedProfile(path, SpeedLimits(max_lateral_acceleration=1000.0), VEHICLE)
    assert np.max(profile.speeds) == SpeedLimits().cruise_speed
    assert profile.desired_speed(90.0) == SpeedLimits().cruise_speed  # the back straight


@pytest.mark.parametrize('values, fragment', [
    ({'cruise_speed': 3.4}, 'below the terminal speed 3.333 m/s'),
    ({'cruise_speed': 10.0 / 3.0}, 'below the terminal speed'),
    ({'max_acceleration': 0.7}, 'max_acceleration 0.7 m/s^2 exceeds f_max / m'),
    ({'max_deceleration': 1.0}, 'max_deceleration'),
])
def test_speed_limits_the_vehicle_cannot_follow_are_refused(values, fragment):
    limits = SpeedLimits(**values)
    with pytest.raises(ValueError, match=re.escape(fragment)):
        limits.check_vehicle(VEHICLE)
    with pytest.raises(ValueError, match=re.escape(fragment)):
        SpeedProfile(trajectory('straight'), limits, VEHICLE)


def test_cruise_above_max_speed_is_refused():
    frictionless = dataclasses.replace(VEHICLE, friction_coefficient=0.0)
    with pytest.raises(ValueError, match='exceeds max_speed'):
        SpeedLimits(cruise_speed=6.0).check_vehicle(frictionless)


@pytest.mark.parametrize('values, field', [
    ({'cruise_speed': 0.0}, 'cruise_speed'),
    ({'cruise_speed': math.nan}, 'cruise_speed'),
    ({'max_acceleration': -0.1}, 'max_acceleration'),
    ({'max_deceleration': math.inf}, 'max_deceleration'),
    ({'max_lateral_acceleration': 0.0}, 'max_lateral_acceleration'),
    ({'start_speed': 0.0}, 'start_speed'),
    ({'start_speed': 3.0}, 'start_speed'),
    ({'curvature_preview': -1.0}, 'curvature_preview'),
    ({'resolution': 0.0}, 'resolution'),
])
def test_speed_limits_are_validated(values, field):
    with pytest.raises(ValueError, match=f'^{field} '):
        SpeedLimits(**values)


# Speed loop.

def test_speed_loop_feed_forward_holds_a_speed_against_friction():
    controller = SpeedController(SpeedLoopGains(), VEHICLE)
    # k_d m V = 0.2 * 75 * 2 = 30 N, no error, no acceleration.
    assert_allclose(controller.update(2.0, 2.0, DT), 30.0, rtol=1e-12)
    assert_allclose(controller.update(2.0, 2.0, DT, desired_acceleration=0.1),
                    30.0 + 75.0 * 0.1, rtol=1e-12)
    proportional = SpeedController(SpeedLoopGains(integral_gain=0.0), VEHICLE)
    assert_allclose(proportional.update(1.0, 1.1, DT), 15.0 - 150.0 * 0.1, atol=1e-12)


def test_speed_loop_is_clamped_to_the_force_limit():
    controller = SpeedController(SpeedLoopGains(), VEHICLE)
    assert controller.update(3.0, 0.0, DT) == VEHICLE.max_throttle_force
    assert controller.update(0.0, 3.0, DT) == -VEHICLE.max_throttle_force


def test_speed_loop_integral_does_not_wind_up_at_the_limit():
    controller = SpeedController(SpeedLoopGains(integral_gain=50.0), VEHICLE)
    for _ in range(1000):  # 10 s far below the desired speed, at full throttle
        assert controller.update(3.0, 0.0, DT) == VEHICLE.max_throttle_force
    assert controller.error_integral == 0.0
    # Once the speed is reached, the force falls back to the feed-forward at once.
    assert_allclose(controller.update(3.0, 3.0, DT), 45.0, rtol=1e-12)


def test_speed_loop_integral_removes_the_error_of_a_wrong_friction_model():
    # The true vehicle has 20 % more friction than the controller assumes.
    true_vehicle = dataclasses.replace(VEHICLE, friction_coefficient=0.24)
    final_speeds = {}
    for integral_gain in (0.0, 20.0):
        controller = SpeedController(SpeedLoopGains(integral_gain=integral_gain), VEHICLE)
        state = model.make_state()
        for _ in range(6000):
            throttle = controller.update(2.0, state[model.SPEED], DT)
            state, _, _ = model.step(state, throttle, 0.0, DT, true_vehicle)
        final_speeds[integral_gain] = state[model.SPEED]
    # Proportional only, in steady state: 30 N + k_p (2 - V) = 0.24 * 75 * V = 18 V.
    assert_allclose(final_speeds[0.0], 2.0 * 165.0 / 168.0, rtol=1e-6)
    assert_allclose(final_speeds[20.0], 2.0, rtol=1e-4)


def test_speed_loop_gains_are_validated():
    with pytest.raises(ValueError, match='^proportional_gain'):
        SpeedLoopGains(proportional_gain=-1.0)
    with pytest.raises(ValueError, match='^integral_gain'):
        SpeedLoopGains(integral_gain=math.inf)
    with pytest.raises(ValueError, match='^acceleration_feedforward'):
        SpeedLoopGains(acceleration_feedforward=1)


# Closed loop, without ROS: the leader on the vehicle model at 100 Hz.

def drive(path, speed_limits, seconds=400.0):
    """
    Drive the default vehicle along ``path`` from rest at waypoint 1 until it stops.

    Returns a dict of figures: cross-track error RMS and max [m] (measured apart from the
    controller, by `Path.closest` with its own hint), top speed [m/s], stop distance
    from the last waypoint [m], run time [s] and the largest steering angle [rad].
    """
    controller = LeaderController(path, VEHICLE, speed_limits=speed_limits)
    _, _, start_heading, _ = path.sample(0.0)
    state = model.make_state(*path.waypoints[0], yaw=start_heading)
    errors, speeds, steering = [], [], []
    arc_length = None
    time = 0.0
    while time < seconds:
        command = controller.update(state[model.X], state[model.Y], state[model.YAW],
                                    state[model.SPEED], DT)
        state, _, _ = model.step(state, command.throttle_force, command.steering_angle, DT,
                                 VEHICLE)
        time += DT
        arc_length, _, error = path.closest(state[:2], hint_s=arc_length)
        errors.append(error)
        speeds.append(state[model.SPEED])
        steering.append(state[model.STEER])
        if command.finished and state[model.SPEED] == 0.0:
            break
    errors = np.array(errors)
    return {
        'rms': float(np.sqrt(np.mean(errors ** 2))),
        'max': float(np.max(np.abs(errors))),
        'top_speed': float(np.max(speeds)),
        'stop_distance': float(np.hypot(*(state[:2] - path.waypoints[-1]))),
        'time': time,
        'stopped': state[model.SPEED] == 0.0,
        'max_steering': float(np.max(np.abs(steering))),
        'final_arc_length': arc_length,
    }


@pytest.fixture(scope='module', params=['racetrack', 'straight', 'figure_eight'])
def closed_loop(request):
    """Drive one trajectory at the cruise speed and print its figures."""
    if request.param == 'figure_eight':
        path = generate_path(FIGURE_EIGHT, R_MIN)
    else:
        path = trajectory(request.param)
    figures = drive(path, SpeedLimits(cruise_speed=CRUISE))
    print(f'\n{request.param}: {path.length:.1f} m in {figures["time"]:.1f} s at cruise '
          f'{CRUISE} m/s: cross-track RMS {figures["rms"]:.4f} m, max {figures["max"]:.4f} m; '
          f'top speed {figures["top_speed"]:.4f} m/s '
          f'({100.0 * (figures["top_speed"] / CRUISE - 1.0):+.2f} % over cruise); '
          f'stopped {figures["stop_distance"]:.4f} m from the last waypoint; '
          f'max steering {math.degrees(figures["max_steering"]):.1f} deg')
    return request.param, path, figures


def test_leader_tracks_the_path_closely(closed_loop):
    name, _, figures = closed_loop
    # Measured: RMS 0.02 (racetrack) and 0.03 m (figure eight), at most 0.07 and 0.10 m.
    assert figures['rms'] <= 0.05
    assert figures['max'] <= 0.2
    if name == 'straight':  # from rest on the line, heading along it: never off it
        assert figures['max'] == 0.0


def test_leader_never_exceeds_the_cruise_speed_by_more_than_1_percent(closed_loop):
    _, _, figures = closed_loop
    assert figures['top_speed'] <= 1.01 * CRUISE  # measured: 0.24 % over at most


def test_leader_stops_at_the_last_waypoint(closed_loop):
    _, path, figures = closed_loop
    assert figures['stopped']
    assert figures['stop_distance'] <= 0.05  # measured: 0.011 m
    assert figures['final_arc_length'] >= path.length - 0.05


def profile_time(path, limits):
    """
    Return the time the speed profile takes: its table's steps, each at constant acceleration.

    V^2 is linear in s between two points of the table (a ramp, a cruise or a stop), so
    a step of ds takes exactly 2 ds / (V_a + V_b).
    """
    profile = SpeedProfile(path, limits, VEHICLE)
    s, speed = profile.arc_lengths, profile.speeds
    return float(np.sum(2.0 * np.diff(s) / (speed[1:] + speed[:-1])))


def test_the_straight_profile_takes_the_closed_form_time():
    # Ramp 0.2 -> 2.5 m/s at 0.3 m/s^2 (7.67 s, 10.35 m), stop 2.5 -> 0 at 0.3 m/s^2
    # (8.33 s, 10.42 m), the rest of the 150 m at 2.5 m/s (51.69 s): 67.69 s.
    limits = SpeedLimits(cruise_speed=CRUISE)
    a, d, v0 = limits.max_acceleration, limits.max_deceleration, limits.start_speed
    ramp, stop = (CRUISE ** 2 - v0 ** 2) / (2.0 * a), CRUISE ** 2 / (2.0 * d)
    expected = (CRUISE - v0) / a + (150.0 - ramp - stop) / CRUISE + CRUISE / d
    assert expected == pytest.approx(67.69, abs=0.01)
    assert profile_time(trajectory('straight'), limits) == pytest.approx(expected, rel=1e-3)


def test_leader_run_times_are_the_speed_profiles(closed_loop):
    # The closed loop drives the profile: its run time is the profile's (straight 67.7 s,
    # racetrack 137.9 s, figure eight 64.3 s) to within a few steps of lag at the start
    # and the stop.
    name, path, figures = closed_loop
    expected = profile_time(path, SpeedLimits(cruise_speed=CRUISE))
    assert figures['time'] == pytest.approx(expected, abs=0.5), name
    if name == 'straight':
        assert figures['time'] == pytest.approx(67.69, abs=0.5)


def test_leader_controller_refuses_a_cruise_at_the_terminal_speed():
    with pytest.raises(ValueError, match='terminal speed'):
        LeaderController(trajectory('straight'), VEHICLE,
                         speed_limits=SpeedLimits(cruise_speed=VEHICLE.terminal_speed))
