"""
The measures of the seed's claims and their verdicts, on synthetic runs with known answers.

`cfc_analysis.settling` (the one settling rule), `cfc_analysis.uncertainty` (intervals over
seeds and verdicts), `cfc_analysis.analysis` (the run's measures) and `cfc_analysis.claims`:
each measure at its edges (a near tie, bodies that touch while their reference points
are apart, a run without orientation data, a run that cannot be read).
"""

import math
import os

from cfc_analysis import analysis, claims, uncertainty
from cfc_analysis.analysis import (claim_metrics, min_body_clearance, orientation_drift,
                                   orientation_errors, run_shape, run_window, RunData,
                                   strain_energy)
from cfc_analysis.claims import INCOMPLETE, NOT_CHECKED, RunResult
from cfc_analysis.settling import cruise_window, detrended
from cfc_analysis.shape import corner_lag, corners, FIT_MIN, longest, wrong_side
from cfc_analysis.uncertainty import Estimate, FAIL, INCONCLUSIVE, PASS
from cfc_core.body import body_corners, clearance
from cfc_core.energy import orientation_fit, ORIENTATION_HELD
from cfc_core.formation import load_formation
from cfc_core.parameters import VehicleParameters
import numpy as np
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FORMATIONS = os.path.join(TOP, 'config', 'formations')
VEHICLE = VehicleParameters()  # wheelbase 1 m, width 0.6 m, overhang 0.1 m
DESIRED = 5.0  # [m] the one edge's desired length in the synthetic runs
SPRING = 1.0  # [N/m] its spring constant


def formation(name):
    return load_formation(os.path.join(FORMATIONS, f'{name}.yaml'))


def noise(duration, rate, seed, smoothing=0.2):
    """Return smooth random noise of unit standard deviation on a ``rate`` grid."""
    rng = np.random.default_rng(seed)
    white = rng.standard_normal(int(round(duration * rate)))
    width = max(1, int(smoothing * rate))
    smooth = np.convolve(white, np.ones(width) / width, mode='same')
    return smooth / np.std(smooth)


def synthetic_run(shape, rotation_rate=0.0, leader_turn_rate=0.0, error=None, energy=None,
                  duration=60.0, rate=100.0, stop=0.0, heading=None, turn=None):
    """
    Return a RunData of a leader driving at 2 m/s and followers on its formation's places.

    The followers' places turn with the leader's heading (``leader_turn_rate`` [rad/s],
    or ``heading(t)`` [rad]) and, on top of that, rotate about the leader at
    ``rotation_rate`` [rad/s], and each by ``turn(name, t)`` [rad] if given. One edge
    (DL = 5 m, k = 1 N/m) has the free-length error ``error(t)`` [m], or the one whose
    energy is ``energy(t)`` [J]. With ``stop`` > 0 the leader brakes to rest over the
    last ``stop`` seconds.
    """
    t = np.arange(0.0, duration, 1.0 / rate)
    speed = np.where(t < duration - stop, 2.0, 2.0 * (duration - t) / max(stop, 1e-9))
    heading = leader_turn_rate * t if heading is None else np.asarray(heading(t), dtype=float)
    step = speed / rate
    leader_xy = np.column_stack([np.cumsum(step * np.cos(heading)),
                                 np.cumsum(step * np.sin(heading))])
    poses = {shape.leader: np.column_stack([t, leader_xy, heading])}
    for name in shape.followers:
        x, y = shape.positions[name]
        turn_of = heading + rotation_rate * t + (0.0 if turn is None else turn(name, t))
        poses[name] = np.column_stack([
            t, leader_xy[:, 0] + np.cos(turn_of) * x - np.sin(turn_of) * y,
            leader_xy[:, 1] + np.sin(turn_of) * x + np.cos(turn_of) * y, heading])
    if energy is not None:
        errors = np.sqrt(2.0 * np.asarray(energy(t), dtype=float) / SPRING)
    else:
        errors = np.asarray((error or (lambda time: 0.0 * time))(t), dtype=float)
        errors = np.broadcast_to(errors, t.shape).copy()
    potential = 0.5 * SPRING * errors ** 2
    return RunData(poses=poses, energy_t=t, potential_energy=potential,
                   torsional_energy=np.zeros_like(t), edge_names=['f1-leader'],
                   desired_lengths=np.array([DESIRED]), free_length_errors=errors[:, None],
                   edge_energies=potential[:, None], leader=shape.leader, start_time=0.0)


def result(name, data, model, **entry):
    values = {'name': name, 'kind': 'main', 'status': 'completed', 'trajectory': 'straight',
              'damping': False, 'shape': 'wedge', 'robots': 3, 'test': None,
              'wall_time': 1.0, 'simulated_time': 1.0}
    values.update(entry)
    return RunResult(values, data, model, claim_metrics(data, model, VEHICLE))


def seeds(name, make, model, count=3, **entry):
    """Return the runs of ``name`` with seeds 1 .. count, ``make(seed)`` their RunData."""
    return [result(name if seed == 1 else f'{name}_seed{seed}', make(seed), model,
                   seed=seed, base=name, **entry) for seed in range(1, count + 1)]


def failed(name, **entry):
    values = {'name': name, 'kind': 'main', 'status': 'failed (exit 1)',
              'trajectory': 'straight', 'damping': False, 'shape': 'wedge', 'robots': 3,
              'test': None, 'wall_time': 1.0, 'simulated_time': None}
    values.update(entry)
    return RunResult(values, error='no complete bag: runs/x/bag')


def decaying(level=0.01, start=1.0, tau=5.0):
    return lambda t: level + start * np.exp(-t / tau)


# -- the settling rule -------------------------------------------------------------------

def test_settling_time_of_an_exponential_decay_is_where_it_enters_the_band():
    t = np.arange(0.0, 60.0, 0.01)
    window = cruise_window(t, decaying()(t), 60.0, DESIRED)
    # The level is the median over the second half, at 45 s; the limit that plus
    # max(50 % of it, 1 % of 5 m); the error falls below it for good at 5 ln(1 / excess).
    level = 0.01 + math.exp(-45.0 / 5.0)
    assert window.level == pytest.approx(level, rel=1e-4)
    assert window.limit == pytest.approx(level + 0.05, rel=1e-4)
    assert window.start == pytest.approx(-5.0 * math.log(level + 0.05 - 0.01), abs=0.011)
    assert window.end == 60.0


def test_an_error_below_the_cruise_level_is_no_transient():
    t = np.arange(0.0, 60.0, 0.01)
    error = np.where(t < 10.0, 0.0, 0.5)  # in formation at first, then a forced 0.5 m
    assert cruise_window(t, error, 60.0, DESIRED).start == 0.0


def test_settling_needs_the_error_to_stay_in_the_band_for_the_hold_time():
    t = np.arange(0.0, 60.0, 0.01)
    # Within the band for 4 s at a time only, then for good from 30 s.
    error = np.where((t < 30.0) & (t % 5.0 > 4.0), 1.0, 0.0)
    assert cruise_window(t, error, 60.0, DESIRED).start == pytest.approx(30.0, abs=0.011)
    never = np.where(t % 5.0 > 4.0, 1.0, 0.0)
    window = cruise_window(t, never, 60.0, DESIRED)
    assert window.start is None and not window.settled
    assert not window.contains(t).any()


def test_the_leaders_final_stop_closes_the_window():
    shape = formation('wedge3')
    data = synthetic_run(shape, error=lambda t: np.where(t < 52.0, 0.01, 1.0), stop=10.0)
    window = run_window(data)
    # 95 % of the top speed: 2 (60 - t) / 10 = 1.9 m/s at 50.5 s, to a sample of 10 ms.
    assert window.end == pytest.approx(50.5, abs=0.015)
    metrics = claim_metrics(data, shape, VEHICLE)
    assert metrics['free_length_error_max_cruise'] == pytest.approx(0.01)
    assert metrics['potential_energy_final'] == pytest.approx(0.5)


def test_detrending_removes_a_slow_deformation_and_keeps_the_swing():
    t = np.arange(0.0, 100.0, 0.01)
    slow = 2.0 * np.sin(2.0 * np.pi * t / 40.0)  # a 40 s deformation, as a corner's
    swing = 0.1 * np.sin(2.0 * np.pi * t / 1.0)  # a 1 s oscillation
    grid, residual = detrended(t, slow + swing)
    assert grid[0] == pytest.approx(2.5) and grid[-1] == pytest.approx(97.49, abs=0.02)
    # A 5 s mean takes all of the 1 s swing's mean (none) and keeps sinc(5 / 40) of the
    # deformation: what is left is the swing and 1 - sinc of the deformation.
    kept = math.sin(math.pi * 5.0 / 40.0) / (math.pi * 5.0 / 40.0)
    expected = math.sqrt((2.0 * (1.0 - kept)) ** 2 / 2.0 + 0.1 ** 2 / 2.0)
    assert np.sqrt(np.mean(residual ** 2)) == pytest.approx(expected, rel=0.01)


# -- uncertainty over seeds ---------------------------------------------------------

@pytest.mark.parametrize('dof, quantile', [(1, 12.7062), (2, 4.3027), (4, 2.7764),
                                           (10, 2.2281), (30, 2.0423)])
def test_t_quantiles_are_the_tables(dof, quantile):
    assert uncertainty.t_quantile(0.975, dof) == pytest.approx(quantile, abs=1e-4)
    assert uncertainty.t_quantile(0.025, dof) == pytest.approx(-quantile, abs=1e-4)


def test_runs_that_agree_have_no_spread_and_one_run_has_no_interval():
    same = uncertainty.over_runs([0.25, 0.25, 0.25])
    assert (same.value, same.low, same.high, same.n) == pytest.approx((0.25, 0.25, 0.25, 3))
    one = uncertainty.over_runs([0.25])
    assert one.value == 0.25 and math.isnan(one.low) and math.isnan(one.high)
    assert uncertainty.below(one, 1.0) == INCONCLUSIVE


def test_positive_measures_are_averaged_on_the_log_scale():
    ratios = uncertainty.over_runs([0.5, 2.0])
    assert ratios.value == pytest.approx(1.0)  # the geometric mean
    # log 0.5 and log 2: mean 0, sample std sqrt(2) ln 2, t(0.975, 1) = 12.706
    half = 12.7062 * math.sqrt(2.0) * math.log(2.0) / math.sqrt(2.0)
    assert ratios.low == pytest.approx(math.exp(-half), rel=1e-4)
    assert ratios.high == pytest.approx(math.exp(half), rel=1e-4)
    signed = uncertainty.over_runs([-1.0, 1.0, 3.0])
    assert signed.value == pytest.approx(1.0)
    assert signed.high - signed.value == pytest.approx(4.3027 * 2.0 / math.sqrt(3.0), rel=1e-4)


@pytest.mark.parametrize('low, high, below, above', [
    (0.1, 0.2, PASS, FAIL), (0.8, 1.2, INCONCLUSIVE, INCONCLUSIVE), (1.1, 1.3, FAIL, PASS),
    (math.nan, math.nan, INCONCLUSIVE, INCONCLUSIVE)])
def test_verdicts_need_the_whole_interval_beyond_the_bound(low, high, below, above):
    estimate = Estimate(0.5 * (low + high), low, high, 3)
    assert uncertainty.below(estimate, 1.0) == below
    assert uncertainty.above(estimate, 1.0) == above


def test_one_verdict_of_many():
    assert uncertainty.combine([PASS, PASS]) == PASS
    assert uncertainty.combine([PASS, INCONCLUSIVE]) == INCONCLUSIVE
    assert uncertainty.combine([INCONCLUSIVE, FAIL, PASS]) == FAIL
    assert uncertainty.combine([]) == INCONCLUSIVE


# -- the run's measures ------------------------------------------------------------------

@pytest.mark.parametrize('turn_rate', [0.0, 0.2])
def test_a_shape_that_keeps_its_places_has_no_orientation_error(turn_rate):
    shape = formation('wedge3')
    t, angles = orientation_errors(synthetic_run(shape, leader_turn_rate=turn_rate), shape)
    # Every 0.1 s of the 60 s run: 0, 0.1 ... 59.9.
    assert t.size == 600 and t[0] == 0.0 and t[-1] == pytest.approx(59.9)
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


def folding(shape, angle, start=10.0, length=20.0):
    """
    Return turn(name, t): the left side swept by +angle, the right by -angle.

    Ramped in over 5 s from ``start``, out over the last 5 s of ``length``.
    """
    def turn(name, t):
        side = 1.0 if shape.positions[name][1] > 0.0 else -1.0
        ramp = np.clip((t - start) / 5.0, 0.0, 1.0) * np.clip((start + length - t) / 5.0,
                                                              0.0, 1.0)
        return side * angle * ramp
    return turn


def vee5_fold(angle=math.radians(130.0)):
    shape = formation('vee5')
    return shape, synthetic_run(shape, turn=folding(shape, angle))


def test_two_followers_turned_opposite_ways_fit_no_rotation_and_read_pi_by_least_squares():
    shape = formation('vee3')
    leader, f1, f2 = (0.0, 0.0), shape.positions['f1'], shape.positions['f2']
    phi = math.radians(120.0)  # each swept back past the leader: a fold
    turned = {'leader': leader,
              'f1': (math.cos(phi) * f1[0] - math.sin(phi) * f1[1],
                     math.sin(phi) * f1[0] + math.cos(phi) * f1[1]),
              'f2': (math.cos(phi) * f2[0] + math.sin(phi) * f2[1],
                     -math.sin(phi) * f2[0] + math.cos(phi) * f2[1])}
    angle, fit, errors = orientation_fit(shape, turned, 0.0)
    assert fit == pytest.approx(abs(math.cos(phi)))  # the mean resultant: cos(phi)
    assert errors['f1'] == pytest.approx(phi) and errors['f2'] == pytest.approx(-phi)
    assert abs(angle) == pytest.approx(math.pi)  # what a bare least-squares angle claims
    assert fit < FIT_MIN


def test_a_fold_does_not_read_as_a_rotation_past_a_quarter_turn_and_loses_the_shape():
    shape, data = vee5_fold()
    found = run_shape(data, shape)
    folded = (found.t > 15.0) & (found.t < 25.0)  # fully folded: +-130 deg
    assert np.all(np.isnan(found.rotation[folded]))
    assert np.nanmax(np.abs(found.rotation)) < ORIENTATION_HELD  # symmetric: no turn at all
    np.testing.assert_allclose(found.error[folded], math.radians(130.0), rtol=1e-9)
    assert found.wrong_side[folded].all()  # every vee follower behind the leader
    metrics = claim_metrics(data, shape, VEHICLE)
    assert metrics['orientation_error_max'] < ORIENTATION_HELD
    # Lost from when the followers cross the leader's lateral axis or the fit fails until
    # they are back: within the 20 s of the fold, over the 10 s it is complete.
    assert 10.0 < metrics['shape_lost_time'] < 20.0


def test_a_rigid_rotation_fits_and_keeps_its_sides_in_the_shapes_own_frame():
    shape = formation('wedge3')
    rate = math.radians(2.0)  # 120 deg in 60 s
    found = run_shape(synthetic_run(shape, rotation_rate=rate), shape)
    np.testing.assert_allclose(found.fit, 1.0)
    np.testing.assert_allclose(found.rotation, rate * found.t, atol=1e-6)
    assert not found.wrong_side.any() and not found.lost.any()


def test_followers_that_swapped_places_are_across_though_a_rotation_fits():
    # The 5-robot wedge with its inner pair swapped (f1 <-> f2) and the outer pair in
    # place: weighted by |d| |a| (25 m^2 inner, 100 m^2 outer), the fit is (2 x 100 +
    # 2 x 25 cos 60 deg) / 250 = 0.9 and claims no turn, but f1 and f2 are each across
    # the leader's path from their places.
    shape = formation('wedge5')
    data = synthetic_run(shape)
    data.poses['f1'], data.poses['f2'] = data.poses['f2'].copy(), data.poses['f1'].copy()
    found = run_shape(data, shape)
    np.testing.assert_allclose(found.fit, 0.9, rtol=1e-6)
    np.testing.assert_allclose(found.rotation, 0.0, atol=1e-9)
    assert found.wrong_side[:, :2].all() and not found.wrong_side[:, 2:].any()
    assert found.lost.all()


@pytest.mark.parametrize('body, across', [((-4.33, -0.9), False), ((-4.33, -1.1), True),
                                          ((0.9, 2.5), False), ((1.1, 2.5), True),
                                          ((-9.0, 6.0), False)])
def test_a_follower_is_across_when_more_than_the_margin_beyond_an_axis(body, across):
    assert wrong_side((-4.330127, 2.5), body) is across
    assert not wrong_side((0.0, 2.5), (5.0, 2.5))  # on the axis: no side ahead or behind


def corner_heading(starts, turn=math.radians(90.0), length=3.0):
    """Return heading(t): a turn of ``turn`` over ``length`` s from each of ``starts``."""
    return lambda t: sum(turn * np.clip((t - start) / length, 0.0, 1.0) for start in starts)


def test_turns_closer_than_the_gap_are_one_corner():
    t = np.arange(0.0, 60.0, 0.1)
    spans = corners(t, corner_heading([10.0, 13.5, 30.0])(t))
    assert len(spans) == 2
    assert spans[0][0] == pytest.approx(10.0, abs=0.11) and spans[0][1] == pytest.approx(
        16.5, abs=0.11)
    assert spans[1][0] == pytest.approx(30.0, abs=0.11)
    assert corners(t, np.zeros_like(t)) == []


@pytest.mark.parametrize('next_corner, recovery', [(25.0, 2.0), (16.0, None)])
def test_a_corner_recovers_when_back_within_the_bound_for_the_hold_before_the_next(
        next_corner, recovery):
    t = np.arange(0.0, 40.0, 0.1)
    error = np.where((t >= 10.0) & (t < 15.0), math.radians(20.0), math.radians(2.0))
    spans = [(10.0, 13.0), (next_corner, next_corner + 3.0)]
    first = corner_lag(t, error, spans, ORIENTATION_HELD)[0]
    assert first.peak == pytest.approx(math.radians(20.0))
    if recovery is None:
        assert first.recovery is None
    else:
        assert first.recovery == pytest.approx(recovery, abs=1e-9)


def test_longest_counts_the_longest_stretch_on_the_grid():
    t = np.arange(0.0, 10.0, 0.5)
    mask = np.zeros(t.size, dtype=bool)
    mask[2:5] = mask[10:16] = True
    assert longest(t, mask) == pytest.approx(3.0)
    assert longest(t, np.zeros(t.size, dtype=bool)) == 0.0


def test_the_strain_energy_is_read_back_from_the_edges_energies():
    data = synthetic_run(formation('wedge3'), error=decaying())
    # k (0.01 DL)^2 / 2 with k = 1 N/m, DL = 5 m
    assert strain_energy(data) == pytest.approx(0.5 * SPRING * (0.01 * DESIRED) ** 2)
    assert strain_energy(data, 0.1) == pytest.approx(0.5 * SPRING * (0.1 * DESIRED) ** 2)


def in_line(gap, shape=None):
    """Return a wedge run whose f1 drives right behind the leader, ``gap`` apart."""
    shape = shape or formation('wedge3')
    data = synthetic_run(shape)
    data.poses['f1'] = data.poses['leader'].copy()
    data.poses['f1'][:, 1] -= gap
    return data


def test_bodies_touch_while_their_reference_points_are_a_wheelbase_and_more_apart():
    clearance, a, b, _ = min_body_clearance(in_line(1.1), VEHICLE)
    assert {a, b} == {'leader', 'f1'}
    assert clearance == pytest.approx(1.1 - 1.2, abs=1e-9)  # body 1.2 m long: 0.1 m overlap
    metrics = claim_metrics(in_line(1.1), None, VEHICLE)
    assert metrics['min_separation'] == pytest.approx(1.1, abs=1e-9)
    assert metrics['min_body_clearance'] == pytest.approx(1.1 - 1.2, abs=1e-9)


def measured_everywhere(data, vehicle):
    """Return `min_body_clearance` as it was: every pair measured at every instant."""
    times = analysis._grid(data, data.vehicles)
    corners = {}
    for name in data.vehicles:
        series = data.poses[name]
        x, y = analysis._interpolate(series, times).T
        yaw = np.interp(times, series[:, 0], np.unwrap(series[:, 3]))
        corners[name] = body_corners(x, y, yaw, vehicle)
    best = (math.inf, None, None, None)
    for i, a in enumerate(data.vehicles):
        for b in data.vehicles[i + 1:]:
            gaps = clearance(corners[a], corners[b])
            k = int(np.argmin(gaps))
            if gaps[k] < best[0]:
                best = (float(gaps[k]), a, b, float(times[k] - data.start_time))
    return best


@pytest.mark.parametrize('seed', range(6))
def test_the_least_body_clearance_is_that_of_measuring_every_pair_at_every_instant(seed):
    generator = np.random.default_rng(seed)
    data = in_line(1.5 + seed % 3, formation('wedge5' if seed % 2 else 'wedge3'))
    for name in data.vehicles[1:]:  # followers that wander: the least is somewhere
        poses = data.poses[name]
        wander = np.cumsum(generator.normal(0.0, 0.02, (len(poses), 2)), axis=0)
        poses[:, 1:3] += wander * (seed % 3 != 0)  # seeds 0 and 3: a constant gap
        poses[:, 3] += 0.2 * np.sin(poses[:, 0] * generator.uniform(0.1, 1.0))
    assert min_body_clearance(data, VEHICLE) == measured_everywhere(data, VEHICLE)


# -- the claims --------------------------------------------------------------------------

@pytest.mark.parametrize('settled, verdict', [(0.01, PASS), (0.2, FAIL)])
def test_settled_energy_claim_compares_with_the_energy_of_a_1_percent_strain(settled, verdict):
    shape = formation('wedge3')
    data = synthetic_run(shape, error=decaying(level=settled))
    claim = claims.claim_settled_energy([result('wedge3_straight_undamped', data, shape)])
    assert claim.verdict == verdict, claim.summary
    assert 'used 1 of 1 runs' in claim.summary


def test_a_run_that_never_settles_fails_the_settled_energy_claim():
    shape = formation('wedge3')
    data = synthetic_run(shape, error=lambda t: np.where(t % 5.0 > 4.0, 1.0, 0.0))
    claim = claims.claim_settled_energy([result('wedge3_straight_undamped', data, shape)])
    assert claim.verdict == FAIL and 'did not settle' in str(claim.rows)


def torsion_runs(trajectory, free, held, count=3, kind='preliminary'):
    """
    Return the preliminary tests 2 (k_t = 0) and 3 (k_t > 0) in ``count`` seeds.

    ``free(seed)`` and ``held(seed)`` give each run's synthetic_run settings.
    """
    runs = []
    for test, make in ((2, free), (3, held)):
        shape = formation(f'prelim{test}')
        name = f'prelim{test}' + ('_straight' if kind == 'torsion' else '')
        runs += seeds(name, lambda seed, shape=shape, make=make: synthetic_run(
            shape, **make(seed)), shape, count=count, kind=kind, test=test,
            trajectory=trajectory)
    return runs


def rotating(degrees_per_second):
    return lambda seed: {'rotation_rate': math.radians(degrees_per_second * (1 + 0.1 * seed))}


def wobbling(degrees):
    """Return settings of a shape that swings +-``degrees`` about its place (held)."""
    return lambda seed: {'turn': lambda name, t: math.radians(degrees) * np.sin(
        0.5 * t + seed)}


def lagging_corners(lag=20.0, settle=2.0):
    """Two corners of the racetrack's kind; the shape lags by ``lag`` deg, then recovers."""
    starts = (15.0, 35.0)

    def turn(name, t):
        inside = sum(((t >= s) & (t < s + 3.0 + settle)).astype(float) for s in starts)
        return -math.radians(lag) * inside
    return lambda seed: {'heading': corner_heading(starts, math.radians(45.0)),
                         'turn': turn}


def test_torsion_pairs_are_the_tests_alike_but_for_their_torsional_springs():
    runs = torsion_runs('straight', wobbling(1.0), wobbling(1.0), count=1)
    prelim1 = formation('prelim1')
    runs.append(result('prelim1', synthetic_run(prelim1), prelim1, kind='preliminary',
                       test=1))  # other springs than test 3's: no pair
    assert [(a.name, b.name) for a, b in claims.torsion_pairs(runs)] == [('prelim2', 'prelim3')]


@pytest.mark.parametrize('free, held, verdict', [
    (rotating(1.0), wobbling(1.0), PASS),   # k_t = 0 turns 60 deg and more, k_t > 0 holds
    (wobbling(1.0), wobbling(1.0), INCONCLUSIVE),  # alike: no effect of the spring
    (rotating(0.1), rotating(1.0), FAIL),   # the spring's run turns more
    (rotating(2.0), rotating(0.5), FAIL)])  # less than without, but 30 deg: not held
def test_torsion_on_the_straight_line_compares_and_judges_held(free, held, verdict):
    claim = claims.claim_torsion(torsion_runs('straight', free, held, kind='torsion'))
    assert claim.verdict == verdict, claim.summary
    assert claim.cases == [('prelim2_straight -> prelim3_straight', verdict)]
    assert 'used 6 of 6 runs' in claim.summary


def test_a_corners_lag_with_full_recovery_passes_on_the_racetrack():
    # With the spring the shape lags 20 deg through each corner and is back 2 s after;
    # without it, it turns away. The lag is reported, not judged.
    claim = claims.claim_torsion(torsion_runs('racetrack', rotating(1.0), lagging_corners()))
    assert claim.verdict == PASS, claim.summary
    row = claim.rows[0]
    assert row[7] == '20.0'  # the corners' peak error, mean [deg]
    assert row[8].startswith('6 of 6')  # two corners in each of three seeds, recovered
    # ... a real rotation with the spring fails though its corners recover:
    claim = claims.claim_torsion(torsion_runs('racetrack', rotating(0.1), rotating(1.0)))
    assert claim.verdict == FAIL, claim.summary


def test_a_held_shape_without_orientation_data_fails_the_torsion_claim():
    runs = torsion_runs('straight', rotating(1.0), wobbling(1.0), kind='torsion')
    blind = runs[3]  # prelim3_straight, seed 1: the followers' poses are gone
    blind.data.poses = {blind.formation.leader: blind.data.poses[blind.formation.leader]}
    blind.metrics = claim_metrics(blind.data, blind.formation, VEHICLE)
    assert blind.metrics['follow_angle_error_rms_cruise'] is None
    claim = claims.claim_torsion(runs)
    assert claim.verdict == FAIL, claim.summary


def test_a_torsion_pair_missing_a_seed_is_incomplete_and_named():
    runs = [run for run in torsion_runs('racetrack', rotating(1.0), wobbling(1.0))
            if run.name != 'prelim2_seed2']
    claim = claims.claim_torsion(runs)
    assert claim.verdict == INCOMPLETE
    assert 'prelim2_seed2 (not in this matrix)' in claim.summary


def damping_runs(undamped, damped):
    """Return a pair's runs in three seeds: ``undamped(seed)``, ``damped(seed)`` energies."""
    shape = formation('wedge3')

    def make(energy):
        return lambda seed: synthetic_run(shape, energy=energy(seed))

    return (seeds('wedge3_straight_undamped', make(undamped), shape)
            + seeds('wedge3_straight_damped', make(damped), shape, damping=True)
            # Other springs: not a pair of either.
            + seeds('vee3_straight_damped', make(undamped), formation('vee3'), damping=True,
                    shape='vee'))


def swinging(amplitude, offset=0):
    return lambda seed: (lambda t: 3.0 + amplitude * noise(60.0, 100.0, seed + offset))


@pytest.mark.parametrize('damped_amplitude, verdict', [(0.1, PASS), (0.8, FAIL),
                                                       (0.3 * 0.995, INCONCLUSIVE)])
def test_damping_claim_needs_the_effect_beyond_its_spread_over_the_seeds(damped_amplitude,
                                                                         verdict):
    runs = damping_runs(swinging(0.3), swinging(damped_amplitude, offset=10))
    pairs = claims.damping_pairs(runs)
    assert [(a.name, b.name) for a, b in pairs] == [('wedge3_straight_undamped',
                                                     'wedge3_straight_damped')]
    claim = claims.claim_damping(runs)
    assert claim.verdict == verdict, claim.summary
    assert 'used 6 of 6 runs' in claim.summary


def test_damping_is_measured_on_the_swing_not_on_a_slow_deformation():
    # The damped run swings less but carries a large slow deformation (a corner's).
    def undamped(seed):
        return lambda t: 3.0 + 0.3 * noise(60.0, 100.0, seed)

    def damped(seed):
        return lambda t: (3.0 + 0.8 * np.sin(2.0 * np.pi * t / 30.0)
                          + 0.1 * noise(60.0, 100.0, seed + 10))

    claim = claims.claim_damping(damping_runs(undamped, damped))
    assert claim.verdict == PASS, claim.summary


def test_a_seed_missing_from_a_pair_makes_the_damping_claim_incomplete():
    runs = damping_runs(swinging(0.3), swinging(0.1, offset=10))
    runs = [run for run in runs if run.name != 'wedge3_straight_damped_seed3']
    claim = claims.claim_damping(runs)
    assert claim.verdict == INCOMPLETE
    assert 'wedge3_straight_damped_seed3 (not in this matrix)' in claim.summary


def vee_runs(own=None, weak=None, trajectory='racetrack', robots=3):
    """Return the pair's runs in three seeds; ``own(seed)``, ``weak(seed)`` their settings."""
    own_shape = formation(f'vee{robots}')
    weak_shape = formation(f'vee{robots}_wedge_constants')
    settings = {'damping': True, 'shape': 'vee', 'trajectory': trajectory, 'robots': robots}

    def runs(name, shape, make, **entry):
        return seeds(name, lambda seed: synthetic_run(shape, **(make or kept)(seed)), shape,
                     **settings, **entry)

    return (runs(f'vee{robots}_{trajectory}_damped', own_shape, own)
            + runs(f'vee{robots}_wedge_constants_{trajectory}', weak_shape, weak,
                   kind='constants'))


def kept(seed):
    return {'error': lambda t: 0.05 + 0.0 * t}


def folds(seed):
    return {'turn': folding(formation('vee3'), math.radians(130.0), start=5.0 + seed)}


def folds_in_seed(which):
    return lambda seed: folds(seed) if seed == which else kept(seed)


@pytest.mark.parametrize('weak, verdict', [
    (folds, PASS),              # every seed folds back past the leader for 10 s and more
    (kept, FAIL),               # every seed keeps its sides and fits a rotation
    (folds_in_seed(2), INCONCLUSIVE),  # one seed of three folds
    (lambda seed: {'rotation_rate': math.radians(8.0)}, FAIL)])  # turns round, as a whole
def test_vee_claim_loses_the_shape_by_sides_and_fit_not_by_a_bound(weak, verdict):
    claim = claims.claim_vee_constants(vee_runs(weak=weak))
    assert claim.verdict == verdict, claim.summary
    assert claim.cases == [('3 robots, racetrack', verdict)]
    assert 'used 6 of 6 runs' in claim.summary


def test_a_large_length_error_that_keeps_its_sides_keeps_the_shape():
    # 20 % of the 5 m free length, steady: deformed, but every follower on its side.
    claim = claims.claim_vee_constants(vee_runs(
        weak=lambda seed: {'error': lambda t: 1.0 + 0.0 * t}))
    assert claim.verdict == FAIL, claim.summary
    assert claim.rows[0][4].startswith('20.00')  # the FLE ratio wedge's / own


def test_vee_claim_fails_when_the_own_constants_lose_the_shape_too():
    claim = claims.claim_vee_constants(vee_runs(own=folds, weak=folds))
    assert claim.verdict == FAIL, claim.summary


def test_vee_claim_counts_the_cases_that_agree():
    runs = vee_runs(weak=folds) + vee_runs(weak=kept, trajectory='straight')
    claim = claims.claim_vee_constants(runs)
    assert claim.cases == [('3 robots, racetrack', PASS), ('3 robots, straight', FAIL)]
    assert claim.summary.startswith('1 of 2 cases agree with the seed; not: 3 robots, '
                                    'straight (FAIL)')


def test_a_needed_run_that_failed_makes_the_claim_incomplete_and_is_named():
    shape = formation('wedge3')
    good = result('wedge3_straight_undamped', synthetic_run(shape, error=decaying()), shape)
    broken = failed('wedge3_straight_damped', damping=True)
    claim = claims.claim_settled_energy([good, broken])
    assert claim.verdict == INCOMPLETE
    assert 'used 1 of 2 runs' in claim.summary and 'wedge3_straight_damped' in claim.summary
    assert 'on the usable runs: PASS' in claim.summary
    for check in (claims.claim_finite, claims.claim_recording, claims.claim_clearance):
        claim = check([good, broken])
        assert claim.verdict == INCOMPLETE and 'wedge3_straight_damped' in claim.summary


def test_a_vee_without_its_partner_in_the_matrix_is_incomplete():
    runs = [run for run in vee_runs(weak=folds)
            if run.base != 'vee3_racetrack_damped']
    claim = claims.claim_vee_constants(runs)
    assert claim.verdict == INCOMPLETE and 'not in this matrix' in claim.summary


def test_clearance_claim_fails_when_bodies_touch_though_reference_points_are_apart():
    shape = formation('wedge3')
    runs = [result('far', synthetic_run(shape), shape), result('near', in_line(1.1), shape)]
    claim = claims.claim_clearance(runs)
    assert claim.verdict == FAIL and 'near' in claim.summary
    assert claim.rows[1][:2] == ['near', '-0.10'] and claim.rows[1][2] == 'leader-f1'
    assert claim.rows[1][4] == '1.10'  # the reference points' distance
    assert claims.claim_clearance(runs[:1]).verdict == PASS
    # 2 m in line: 0.8 m between the bodies; a 1 m margin fails it, 0.5 m does not.
    apart = [result('apart', in_line(2.0), shape)]
    assert claims.claim_clearance(apart).verdict == PASS
    assert claims.claim_clearance(apart, safety_margin=1.0).verdict == FAIL


def test_short_mode_checks_only_what_a_few_seconds_show():
    shape = formation('wedge3')
    runs = [result('wedge3_straight_undamped', synthetic_run(shape), shape)]
    verdicts = [claim.verdict for claim in claims.check_claims(runs, short=True)]
    assert verdicts == [NOT_CHECKED] * 4 + [PASS] * 3


def test_recording_check_fails_on_a_run_recorded_below_its_rate_or_with_gaps():
    shape = formation('wedge3')
    runs = [result('full', synthetic_run(shape, rate=100.0), shape)]
    assert claims.claim_recording(runs).verdict == PASS
    slow = synthetic_run(shape, rate=40.0)
    gappy = synthetic_run(shape, rate=100.0)
    gappy.poses['f2'] = np.delete(gappy.poses['f2'], slice(1000, 1050), axis=0)  # 0.5 s
    for name, data in (('slow', slow), ('gappy', gappy)):
        claim = claims.claim_recording(runs + [result(name, data, shape)])
        assert claim.verdict == FAIL and name in claim.summary, claim.summary


# -- the figures -------------------------------------------------------------------------

def test_a_straight_runs_positions_figure_is_fitted_to_its_strip_with_the_bodies(
        tmp_path, monkeypatch):
    from cfc_analysis import plots
    shape = formation('wedge3')
    data = synthetic_run(shape)  # 120 m along x, the wedge 5 m wide
    drawn = []
    monkeypatch.setattr(plots, '_snapshot', lambda series, leader, instant, vehicle,
                        colours: drawn.append(instant) or [])
    path = tmp_path / 'positions.png'
    plots.plot_positions(data, str(path))
    height, width = plt_image_size(path)
    # 128 m by 17 m of paths and margin at equal aspect: a strip at the least aspect,
    # 0.2, plus 1.6 in for the labels and the legend, 11 in wide.
    assert width / height == pytest.approx(11.0 / (11.0 * 0.2 + 1.6), rel=0.02)
    assert drawn == pytest.approx([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])


def test_a_snapshot_is_a_line_from_the_leader_to_each_follower_and_every_body():
    from cfc_analysis import plots
    from cfc_core.body import body_corners
    vehicle = VehicleParameters()
    t = np.array([0.0, 2.0])
    series = {  # t, x, y, yaw: the leader along x at 1 m/s, f1 1 m behind, 2 m left
        'leader': np.column_stack([t, t, np.zeros(2), np.zeros(2)]),
        'f1': np.column_stack([t, t - 1.0, np.full(2, 2.0), np.full(2, 0.5)]),
        'f2': np.column_stack([t + 1.5, t, np.zeros(2), np.zeros(2)]),  # from 1.5 s
    }
    colours = {'leader': 'a', 'f1': 'b', 'f2': 'c'}
    drawn = plots._snapshot(series, 'leader', 1.0, vehicle, colours)
    assert [(line is None, colour) for line, _, colour in drawn] == [(True, 'a'), (False, 'b')]
    np.testing.assert_allclose(drawn[1][0], [[1.0, 0.0], [0.0, 2.0]])
    np.testing.assert_allclose(drawn[0][1], body_corners(1.0, 0.0, 0.0, vehicle))
    np.testing.assert_allclose(drawn[1][1], body_corners(0.0, 2.0, 0.5, vehicle))
    assert plots._snapshot(series, 'leader', 2.5, vehicle, {}) == []  # the leader ended


def plt_image_size(path):
    import matplotlib.image
    image = matplotlib.image.imread(str(path))
    return image.shape[0], image.shape[1]
