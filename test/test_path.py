"""Waypoint files and the path of lines and arcs through them (SPEC section 3, seed ch. 5)."""

import math
import os

from cfc_core.parameters import VehicleParameters
from cfc_core.path import Arc, generate_path, Line, load_path, wrap_angle
from cfc_core.waypoints import load_waypoints
import numpy as np
from numpy.testing import assert_allclose
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAJECTORIES = os.path.join(TOP, 'config', 'trajectories')
VEHICLE = VehicleParameters()
R_MIN = VEHICLE.min_turning_radius
GEOMETRY_TOLERANCE = 1e-9  # [m] and [rad]

# Waypoint lists that exercise every branch of the construction.
CASES = {
    'straight': [[0.0, 0.0], [150.0, 0.0]],
    'collinear': [[0.0, 0.0], [5.0, 0.0], [12.0, 0.0]],
    'quarter_left': [[0.0, 0.0], [10.0, 0.0], [10.0 + R_MIN, 8.0]],
    'quarter_right': [[0.0, 0.0], [10.0, 0.0], [10.0 + R_MIN, -8.0]],
    'acute': [[0.0, 0.0], [10.0, 0.0], [3.0, 4.0]],
    'reversal': [[0.0, 0.0], [10.0, 0.0], [4.0, 0.0]],
    'on_circle': [[0.0, 0.0], [10.0, 0.0], [10.0 + R_MIN, R_MIN], [10.0 + R_MIN, 9.0]],
    'zigzag': [[0.0, 0.0], [8.0, 3.0], [14.0, -2.0], [22.0, 5.0], [25.0, -4.0]],
    'diagonal_start': [[1.0, 2.0], [-4.0, 9.0], [-12.0, 3.0], [-3.0, -6.0]],
    'figure_eight': [[0.0, 0.0], [20.0, 0.0], [20.0, 15.0], [10.0, 15.0], [10.0, -10.0],
                     [0.0, -10.0], [0.0, 5.0]],
}


def case_path(name):
    """Return the path of a named case, or of a waypoint file of config/trajectories."""
    if name in CASES:
        return generate_path(CASES[name], R_MIN)
    return load_path(os.path.join(TRAJECTORIES, f'{name}.yaml'), R_MIN)


ALL_PATHS = sorted(CASES) + ['racetrack']


@pytest.mark.parametrize('name', ALL_PATHS)
def test_path_passes_through_every_waypoint(name):
    path = case_path(name)
    x, y, _, _ = path.sample(path.waypoint_arc_lengths)
    assert_allclose(np.column_stack([x, y]), path.waypoints, rtol=0.0,
                    atol=GEOMETRY_TOLERANCE)
    assert np.all(np.diff(path.waypoint_arc_lengths) > 0.0)


@pytest.mark.parametrize('name', ALL_PATHS)
def test_path_is_continuous_in_position_and_heading_at_every_joint(name):
    path = case_path(name)
    for before, after in zip(path.segments, path.segments[1:]):
        assert_allclose(before.end_point, after.start_point, rtol=0.0,
                        atol=GEOMETRY_TOLERANCE)
        assert_allclose(wrap_angle(after.start_heading - before.end_heading), 0.0,
                        rtol=0.0, atol=GEOMETRY_TOLERANCE)
    # And through sample(), just before and after each joint.
    joints = path.segment_starts[1:]
    _, _, heading_before, _ = path.sample(joints - 1e-7)
    _, _, heading_after, _ = path.sample(joints + 1e-7)
    assert_allclose(wrap_angle(heading_after - heading_before), 0.0, rtol=0.0,
                    atol=1e-6 / R_MIN)


@pytest.mark.parametrize('name', ALL_PATHS)
def test_curvature_never_exceeds_the_inverse_turning_radius(name):
    path = case_path(name)
    s, x, y, heading, curvature = path.sample_uniform(0.005)
    assert np.max(np.abs(curvature)) <= 1.0 / R_MIN * (1.0 + 1e-12)
    # The curvature the samples show, independent of the segments' own value.
    turning = np.abs(wrap_angle(np.diff(heading))) / np.diff(s)
    assert np.max(turning) <= 1.0 / R_MIN * (1.0 + 1e-6)
    # Positions advance by the arc length step: the parametrisation is by arc length.
    assert_allclose(np.hypot(np.diff(x), np.diff(y)), np.diff(s), rtol=1e-5)


@pytest.mark.parametrize('name', ALL_PATHS)
def test_sample_at_the_length_is_the_last_waypoint(name):
    path = case_path(name)
    x, y, _, _ = path.sample(path.length)
    assert_allclose((x, y), path.waypoints[-1], rtol=0.0, atol=GEOMETRY_TOLERANCE)
    assert_allclose(path.sample(0.0)[:2], path.waypoints[0], rtol=0.0,
                    atol=GEOMETRY_TOLERANCE)
    # Beyond the ends the path is clamped.
    assert path.sample(path.length + 10.0) == path.sample(path.length)
    assert path.sample(-1.0) == path.sample(0.0)


@pytest.mark.parametrize('name', ['zigzag', 'racetrack', 'figure_eight'])
def test_vectorised_sample_equals_scalar_sample(name):
    path = case_path(name)
    s = np.linspace(0.0, path.length, 97)
    vectorised = np.array(path.sample(s)).T
    scalar = np.array([path.sample(float(value)) for value in s])
    assert_allclose(vectorised, scalar, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize('spacing', [0.1, 0.37, 1000.0])
def test_sample_uniform_covers_the_path_with_steps_no_longer_than_asked(spacing):
    path = case_path('zigzag')
    s, x, y, _, _ = path.sample_uniform(spacing)
    assert s[0] == 0.0 and s[-1] == path.length
    assert np.max(np.diff(s)) <= spacing
    assert_allclose((x[-1], y[-1]), path.waypoints[-1], rtol=0.0, atol=GEOMETRY_TOLERANCE)


@pytest.mark.parametrize('straight, rise', [(10.0, 8.0), (3.0, 5.0), (0.5, 30.0)])
@pytest.mark.parametrize('side', [1.0, -1.0])
def test_right_angle_turn_has_the_closed_form_length(straight, rise, side):
    # Waypoint 3 a turning radius to the side of waypoint 2: the arc is a quarter circle
    # about (a, +-R) ending at (a + R, +-R), then a straight of |b| - R along y.
    # Length: a + R pi / 2 + (|b| - R).
    quarter = generate_path([[0.0, 0.0], [straight, 0.0], [straight + R_MIN, side * rise]],
                            R_MIN)
    assert_allclose(quarter.length, straight + R_MIN * math.pi / 2.0 + (rise - R_MIN),
                    rtol=1e-12)
    assert [type(segment) for segment in quarter.segments] == [Line, Arc, Line]
    assert_allclose(quarter.arcs[0].sweep, side * math.pi / 2.0, rtol=1e-12)
    # Waypoint 3 square to the side of waypoint 2, at (a, +-b): the centre is (a, +-R),
    # D = b - R, the arc sweeps pi - acos(R / D) and the straight is sqrt(D^2 - R^2).
    distance = rise - R_MIN
    if distance <= R_MIN:
        return
    square = generate_path([[0.0, 0.0], [straight, 0.0], [straight, side * rise]], R_MIN)
    expected = (straight + R_MIN * (math.pi - math.acos(R_MIN / distance))
                + math.sqrt(distance ** 2 - R_MIN ** 2))
    assert_allclose(square.length, expected, rtol=1e-12)


@pytest.mark.parametrize('back', [0.5, 6.0, 40.0])
def test_reversal_turns_left_with_the_closed_form_length(back):
    # Waypoint 3 c metres straight behind waypoint 2: a left turn of 2 (pi - atan(c / R)),
    # then a straight of c metres, on the mirror image, about the line from waypoint 3 to
    # the centre, of the first straight's line (the other tangent from waypoint 3).
    path = generate_path([[0.0, 0.0], [10.0, 0.0], [10.0 - back, 0.0]], R_MIN)
    sweep = 2.0 * (math.pi - math.atan(back / R_MIN))
    assert_allclose(path.arcs[0].sweep, sweep, rtol=1e-12)
    assert_allclose(path.length, 10.0 + R_MIN * sweep + back, rtol=1e-12)
    assert_allclose(wrap_angle(path.sample(path.length)[2] - sweep), 0.0, rtol=0.0,
                    atol=1e-12)
    assert_allclose(path.segments[-1].length, back, rtol=1e-12)


def test_collinear_waypoints_give_no_arc_and_the_direct_length():
    path = case_path('collinear')
    assert path.arcs == ()
    assert_allclose(path.length, 12.0, rtol=1e-15)


def test_waypoint_on_the_turning_circle_ends_the_arc_on_it():
    path = case_path('on_circle')
    # Turn at waypoint 2 ends exactly on waypoint 3: a quarter circle, no straight.
    assert [type(segment) for segment in path.segments] == [Line, Arc, Line]
    assert_allclose(path.arcs[0].sweep, math.pi / 2.0, rtol=1e-12)


@pytest.mark.parametrize('waypoints, refused, turn', [
    ([[0.0, 0.0], [10.0, 0.0], [11.0, 1.0]], 'waypoint 3 (11.0, 1.0)', 2),
    ([[0.0, 0.0], [10.0, 0.0], [10.0, -1.0]], 'waypoint 3 (10.0, -1.0)', 2),
    ([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [21.0, -1.0]], 'waypoint 4 (21.0, -1.0)', 3),
    ([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [9.0, 9.5]], 'waypoint 4 (9.0, 9.5)', 3),
])
def test_waypoint_inside_the_turning_circle_is_refused_by_name(waypoints, refused, turn):
    with pytest.raises(ValueError) as caught:
        generate_path(waypoints, R_MIN)
    message = str(caught.value)
    assert message == (f'{refused} lies inside the turning circle (R = {R_MIN:.3f} m) of '
                       f'the turn at waypoint {turn}; that part of the path cannot be '
                       f'generated')


def test_the_refused_trajectory_file_names_its_waypoint():
    file_path = os.path.join(TRAJECTORIES, 'refused_inside_turning_circle.yaml')
    load_waypoints(file_path)  # well formed: only the path is impossible
    with pytest.raises(ValueError) as caught:
        load_path(file_path, R_MIN)
    message = str(caught.value)
    assert message.startswith(f'{file_path}: waypoint 3 (31.0, 1.0) lies inside the '
                              f'turning circle (R = 1.732 m) of the turn at waypoint 2')
    assert '\n' not in message


def test_a_larger_turning_radius_refuses_what_a_smaller_one_accepts():
    waypoints = [[0.0, 0.0], [10.0, 0.0], [13.0, 3.0]]
    generate_path(waypoints, R_MIN)
    with pytest.raises(ValueError, match=r'^waypoint 3 \(13\.0, 3\.0\) lies inside'):
        generate_path(waypoints, 4.0)


@pytest.mark.parametrize('radius', [0.0, -1.0, math.inf, math.nan])
def test_bad_turning_radius_is_refused(radius):
    with pytest.raises(ValueError, match='turning_radius'):
        generate_path(CASES['zigzag'], radius)


# Waypoint files: (text, the message after "<path>: ").
BAD_FILES = {
    'malformed': ('frame_id: map\nwaypoints: [[0, 0], [1, 0]\n', 'malformed YAML'),
    'not_a_mapping': ('- [0, 0]\n- [1, 0]\n', 'expected a mapping'),
    'typo': ('frame_id: map\nwaypoint: [[0, 0], [1, 0]]\n', "unknown key 'waypoint'"),
    'missing_frame': ('waypoints: [[0, 0], [1, 0]]\n', "missing key 'frame_id'"),
    'missing_waypoints': ('frame_id: map\n', "missing key 'waypoints'"),
    'empty_frame': ("frame_id: ''\nwaypoints: [[0, 0], [1, 0]]\n", 'frame_id: must not'),
    'frame_not_text': ('frame_id: 3\nwaypoints: [[0, 0], [1, 0]]\n', 'frame_id: expected'),
    'waypoints_not_list': ('frame_id: map\nwaypoints: {x: 0}\n', 'waypoints: expected'),
    'three_values': ('frame_id: map\nwaypoints: [[0, 0], [1, 2, 3]]\n',
                     'waypoint 2: expected [x, y], two numbers in metres, got [1, 2, 3]'),
    'text_value': ("frame_id: map\nwaypoints: [[0, 0], [1, 'a']]\n", 'waypoint 2: expected'),
    'boolean_value': ('frame_id: map\nwaypoints: [[0, 0], [1, true]]\n', 'waypoint 2:'),
    'one_waypoint': ('frame_id: map\nwaypoints: [[0, 0]]\n',
                     'waypoints: at least two are needed, got 1'),
    'no_waypoints': ('frame_id: map\nwaypoints: []\n',
                     'waypoints: at least two are needed, got 0'),
    'not_finite': ('frame_id: map\nwaypoints: [[0, 0], [1, 0], [.nan, 2.0]]\n',
                   'waypoint 3 (nan, 2.0): coordinates must be finite'),
    'infinite': ('frame_id: map\nwaypoints: [[0, 0], [-.inf, 0]]\n', 'waypoint 2 (-inf, 0.0)'),
    'repeated': ('frame_id: map\nwaypoints: [[0, 0], [1, 0], [4.0, 0.5], [4.0, 0.5]]\n',
                 'waypoint 4 (4.0, 0.5) repeats waypoint 3'),
    'name_not_text': ('frame_id: map\nname: [a]\nwaypoints: [[0, 0], [1, 0]]\n',
                      'name: expected a string'),
}


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_bad_waypoint_file_is_refused_with_one_line_naming_file_and_field(case, tmp_path):
    text, expected = BAD_FILES[case]
    file_path = tmp_path / f'{case}.yaml'
    file_path.write_text(text)
    with pytest.raises(ValueError) as caught:
        load_waypoints(file_path)
    message = str(caught.value)
    assert message.startswith(f'{file_path}: {expected}'), message
    assert '\n' not in message


def test_missing_waypoint_file_is_refused(tmp_path):
    file_path = tmp_path / 'absent.yaml'
    with pytest.raises(ValueError, match=r'absent\.yaml: cannot read: No such file'):
        load_waypoints(file_path)
    with pytest.raises(ValueError, match=r'absent\.yaml: cannot read'):
        load_path(file_path, R_MIN)


def test_waypoint_file_fields_are_loaded(tmp_path):
    file_path = tmp_path / 'loop.yaml'
    file_path.write_text('frame_id: map\nwaypoints: [[0, 0], [3, 4.5]]\n')
    loaded = load_waypoints(file_path)
    assert loaded.frame_id == 'map'
    assert loaded.name == 'loop'
    assert loaded.waypoints.shape == (2, 2)
    assert loaded.waypoints.dtype == float
    assert not loaded.waypoints.flags.writeable
    assert_allclose(loaded.waypoints, [[0.0, 0.0], [3.0, 4.5]], rtol=0.0, atol=0.0)


@pytest.mark.parametrize('name', ['straight', 'racetrack', 'racetrack_sharp',
                                  'refused_inside_turning_circle'])
def test_shipped_trajectory_files_load(name):
    loaded = load_waypoints(os.path.join(TRAJECTORIES, f'{name}.yaml'))
    assert loaded.frame_id == 'map'
    assert loaded.name == name
    assert loaded.description


def test_straight_is_long_enough_for_a_minute_at_cruise():
    path = case_path('straight')
    assert path.arcs == ()
    assert_allclose(path.waypoints, [[0.0, 0.0], [150.0, 0.0]], rtol=0.0, atol=0.0)
    assert path.length == 150.0  # a minute at 2.5 m/s


def test_racetrack_has_turns_at_the_minimum_turning_radius_and_gentle_curves():
    path = case_path('racetrack')
    sweeps = np.degrees(np.abs([arc.sweep for arc in path.arcs]))
    assert np.sum(sweeps >= 35.0) >= 6, sweeps  # the corners, two turns each
    assert np.sum(sweeps <= 30.0) >= 2, sweeps  # the gentle curves
    assert np.max(sweeps) < 60.0, sweeps  # no square corner: see racetrack_sharp
    assert all(arc.radius == R_MIN for arc in path.arcs)
    straights = [segment.length for segment in path.segments if isinstance(segment, Line)]
    assert max(straights) >= 50.0 and sum(length >= 15.0 for length in straights) >= 3
    # 90 to 150 s at 2.5 m/s, counting the slower arcs, the ramp and the stop.
    assert 200.0 <= path.length <= 300.0
    # Closed-ish: the end is near the start but not on it.
    assert 1.0 < np.hypot(*(path.waypoints[-1] - path.waypoints[0])) < 10.0


def test_sharp_racetrack_has_square_corners_at_the_minimum_turning_radius():
    path = load_path(os.path.join(TRAJECTORIES, 'racetrack_sharp.yaml'), R_MIN)
    sweeps = np.degrees(np.abs([arc.sweep for arc in path.arcs]))
    assert np.sum(sweeps >= 80.0) >= 4, sweeps


def figure_eight_crossing():
    """Return the path of the figure-eight case and the arc lengths of its first crossing."""
    path = case_path('figure_eight')
    first = path.segments[0]
    # The straight that runs down from the turn at waypoint 4 to waypoint 5 crosses the
    # first straight (y = 0).
    down = next(number for number, segment in enumerate(path.segments)
                if isinstance(segment, Line) and segment.end == (10.0, -10.0))
    segment = path.segments[down]
    along = segment.start[1] / (segment.start[1] - segment.end[1])  # where y = 0
    crossing_x = segment.start[0] + along * (segment.end[0] - segment.start[0])
    assert first.start[0] < crossing_x < first.end[0]
    return path, crossing_x, crossing_x, path.segment_starts[down] + along * segment.length


def test_figure_eight_crosses_itself():
    path, crossing_x, s_first, s_second = figure_eight_crossing()
    assert_allclose(path.sample(s_first)[:2], (crossing_x, 0.0), rtol=0.0, atol=1e-9)
    assert_allclose(path.sample(s_second)[:2], (crossing_x, 0.0), rtol=0.0, atol=1e-9)
    assert s_second - s_first > 10.0


@pytest.mark.parametrize('offset_x, offset_y', [(0.05, 0.03), (-0.2, 0.1), (0.0, -0.15),
                                                (0.1, -0.4)])
def test_closest_stays_on_the_branch_of_its_hint_at_a_crossing(offset_x, offset_y):
    path, crossing_x, s_first, s_second = figure_eight_crossing()
    _, _, heading_second, _ = path.sample(s_second)
    point = (crossing_x + offset_x, offset_y)
    # First branch: heading +x, left is +y.
    s, distance, cross_track = path.closest(point, hint_s=s_first - 0.5)
    assert_allclose((s, distance, cross_track), (s_first + offset_x, abs(offset_y), offset_y),
                    rtol=0.0, atol=1e-9)
    # Second branch, driven along the down-going straight: left is the side of its normal.
    normal = (-math.sin(heading_second), math.cos(heading_second))
    lateral = offset_x * normal[0] + offset_y * normal[1]
    along = offset_x * math.cos(heading_second) + offset_y * math.sin(heading_second)
    s, distance, cross_track = path.closest(point, hint_s=s_second - 0.5)
    assert_allclose((s, distance, cross_track), (s_second + along, abs(lateral), lateral),
                    rtol=0.0, atol=1e-9)
    # Without a hint: the nearer branch of the two.
    s, distance, _ = path.closest(point)
    assert_allclose(distance, min(abs(offset_y), abs(lateral)), rtol=0.0, atol=1e-9)


@pytest.mark.parametrize('name', ['zigzag', 'racetrack', 'figure_eight', 'reversal'])
def test_closest_is_exact_against_dense_sampling(name):
    path = case_path(name)
    s_dense, x_dense, y_dense, _, _ = path.sample_uniform(0.002)
    generator = np.random.default_rng(7)
    for s_true in generator.uniform(0.0, path.length, 40):
        x, y, heading, _ = path.sample(s_true)
        lateral = generator.uniform(-0.8, 0.8)
        point = (x - lateral * math.sin(heading), y + lateral * math.cos(heading))
        s, distance, cross_track = path.closest(point, hint_s=s_true - 0.3)
        dense = np.hypot(x_dense - point[0], y_dense - point[1])
        in_window = (s_dense >= s_true - 2.3) & (s_dense <= s_true + 4.7)
        # Exact: never farther than the best dense sample, and at most the sampling
        # error closer.
        assert distance <= np.min(dense[in_window]) + 1e-12
        assert distance >= np.min(dense[in_window]) - 0.002
        # The point was put on the normal at s_true, less than R away: its foot.
        assert_allclose((s, distance, cross_track), (s_true, abs(lateral), lateral),
                        rtol=0.0, atol=1e-9)
        x_found, y_found, heading_found, _ = path.sample(s)
        assert_allclose(np.hypot(point[0] - x_found, point[1] - y_found), distance,
                        rtol=0.0, atol=1e-9)
        assert abs(cross_track) <= distance + 1e-12


def test_closest_on_an_arc_is_the_radial_foot():
    path = case_path('quarter_left')
    arc = path.arcs[0]
    start = path.segment_starts[1]
    for fraction, radius in [(0.0, 0.5), (0.3, 1.0), (0.5, 2.5), (1.0, 3.0), (0.7, 0.0)]:
        angle = arc.start_angle + fraction * arc.sweep
        point = (arc.center[0] + radius * math.cos(angle),
                 arc.center[1] + radius * math.sin(angle))
        s, distance, cross_track = path.closest(point)
        if radius == 0.0:  # the centre: every point of the arc is as near
            assert_allclose(distance, R_MIN, rtol=1e-12)
            continue
        assert_allclose((s, distance, cross_track),
                        (start + fraction * arc.length, abs(radius - R_MIN),
                         R_MIN - radius), rtol=0.0, atol=1e-9)


def test_closest_beyond_the_end_reports_the_end_and_the_lateral_offset():
    path = case_path('straight')
    s, distance, cross_track = path.closest((153.0, -4.0))
    assert_allclose((s, distance, cross_track), (150.0, 5.0, -4.0), rtol=0.0, atol=1e-12)
    s, distance, cross_track = path.closest((153.0, -4.0), hint_s=149.0)
    assert_allclose(s, 150.0, rtol=0.0, atol=1e-12)
