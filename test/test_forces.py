"""The spring, torsional-spring and damper laws (seed eq. 4-29 ... 4-43) and the energy."""

import math
import os

from cfc_core.energy import formation_energy, orientation_error
from cfc_core.forces import (damper_force, follower_forces, length_rate,
                             linear_spring_force, rotate, torsional_angle,
                             torsional_spring_force)
from cfc_core.formation import load_formation
from cfc_core.model import rk4_step
import numpy as np
from numpy.testing import assert_allclose
import pytest

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
PRESETS = ['wedge3', 'wedge5', 'vee3', 'vee5', 'prelim8']


def preset(name):
    return load_formation(os.path.join(CONFIG, 'formations', name + '.yaml'))


def test_linear_spring_known_values():
    # Stretched 1 m along x with k = 2: 2 N toward the neighbour.
    assert_allclose(linear_spring_force(2.0, np.array([6.0, 0.0]), 5.0), [2.0, 0.0])
    # Compressed 1 m along y: pushed away from the neighbour.
    assert_allclose(linear_spring_force(1.0, np.array([0.0, 4.0]), 5.0), [0.0, -1.0])
    assert_allclose(linear_spring_force(1.0, np.array([3.0, 4.0]), 5.0), [0.0, 0.0])


@pytest.mark.parametrize('length', [0.5, 4.0, 5.0, 7.5])
@pytest.mark.parametrize('angle', np.linspace(-math.pi, math.pi, 7))
def test_linear_spring_restores_and_is_equal_and_opposite(length, angle):
    r_i = np.array([1.0, -2.0])
    r_j = r_i + length * np.array([math.cos(angle), math.sin(angle)])
    on_i = linear_spring_force(1.5, r_j - r_i, 5.0)
    on_j = linear_spring_force(1.5, r_i - r_j, 5.0)
    assert_allclose(on_i, -on_j, atol=1e-15)
    unit = (r_j - r_i) / length
    assert on_i @ unit == pytest.approx(1.5 * (length - 5.0))  # toward j only when stretched
    assert_allclose(on_i - (on_i @ unit) * unit, [0.0, 0.0], atol=1e-12)


def test_torsional_angle_signs_and_wrap():
    u_d = np.array([1.0, 0.0])
    assert torsional_angle(u_d, np.array([1.0, 1.0])) == pytest.approx(math.pi / 4)
    assert torsional_angle(u_d, np.array([1.0, -1.0])) == pytest.approx(-math.pi / 4)
    assert torsional_angle(u_d, np.array([-1.0, 1e-12])) == pytest.approx(math.pi)
    assert torsional_angle(u_d, np.array([0.0, -3.0])) == pytest.approx(-math.pi / 2)


def test_torsional_spring_known_value_is_perpendicular():
    force, angle = torsional_spring_force(3.0, np.array([0.0, 5.0]), np.array([1.0, 0.0]))
    # dtheta = +pi/2, |L| = 5: magnitude 3 (pi/2) / 5 along k x L_hat = (-1, 0).
    assert angle == pytest.approx(math.pi / 2)
    assert_allclose(force, [-3.0 * (math.pi / 2) / 5.0, 0.0], atol=1e-15)


@pytest.mark.parametrize('sense', [1.0, -1.0])
@pytest.mark.parametrize('heading', [0.0, 1.0, -2.5])
def test_torsional_spring_restores_both_senses(sense, heading):
    u_d = rotate(np.array([1.0, 0.0]), heading)
    r_j = np.array([0.0, 0.0])
    r_i = r_j - 5.0 * rotate(u_d, sense * 0.3)  # the edge i->j turned by +-0.3 rad
    force, angle = torsional_spring_force(3.0, r_j - r_i, u_d)
    assert angle == pytest.approx(sense * 0.3)
    assert np.linalg.norm(force) == pytest.approx(3.0 * 0.3 / 5.0)  # k_t |dtheta| / |L|
    moved = r_i + 1e-3 * force / np.linalg.norm(force)
    assert abs(torsional_angle(u_d, r_j - moved)) < abs(angle)
    assert abs(force @ (r_j - r_i)) < 1e-12  # no stretching component


def test_damper_is_dissipative_with_known_value():
    vector = np.array([0.0, 2.0])  # j is 2 m in +y of i
    # j moving away at 0.5 m/s: the edge grows; the damper pulls i toward j.
    rate = length_rate(vector, np.zeros(2), np.array([0.0, 0.5]))
    assert rate == pytest.approx(0.5)
    assert_allclose(damper_force(0.4, vector, rate), [0.0, 0.2])
    # Power of the pair's damper forces on their velocities is -c rate^2 <= 0.
    v_i, v_j = np.array([0.3, -0.2]), np.array([-0.1, 0.6])
    rate = length_rate(vector, v_i, v_j)
    power = damper_force(0.4, vector, rate) @ v_i + damper_force(0.4, -vector, rate) @ v_j
    assert power == pytest.approx(-0.4 * rate ** 2)
    assert power < 0.0


def test_zero_length_edge_gives_zero_force_not_nan():
    zero = np.zeros(2)
    assert_allclose(linear_spring_force(1.0, zero, 5.0), zero)
    force, angle = torsional_spring_force(3.0, zero, np.array([1.0, 0.0]))
    assert_allclose(force, zero)
    assert angle == 0.0
    assert_allclose(damper_force(1.0, zero, 1.0), zero)
    assert length_rate(zero, np.ones(2), -np.ones(2)) == 0.0


@pytest.mark.parametrize('name', PRESETS)
@pytest.mark.parametrize('heading', [0.0, 0.7, math.pi / 2, -2.9, math.pi])
@pytest.mark.parametrize('origin', [(0.0, 0.0), (-40.0, 17.5)])
def test_zero_force_in_the_desired_formation(name, heading, origin):
    formation = preset(name)
    positions = formation.world_positions(*origin, heading)
    velocity = 2.0 * np.array([math.cos(heading), math.sin(heading)])
    velocities = {vehicle: velocity for vehicle in formation.vehicles}
    for follower in formation.followers:
        forces = follower_forces(formation, follower, positions, velocities, heading)
        assert_allclose(forces.resultant, [0.0, 0.0], atol=1e-12)
    energy = formation_energy(formation, positions, heading)
    assert energy.potential_energy == pytest.approx(0.0, abs=1e-20)
    assert energy.torsional_energy == pytest.approx(0.0, abs=1e-20)
    assert orientation_error(formation, positions, heading) == pytest.approx(0.0, abs=1e-12)


def test_a_rotated_shape_is_a_torsional_error_only():
    formation = preset('wedge3')
    leader_heading = 0.4
    rotated = formation.world_positions(0.0, 0.0, leader_heading + 0.2)
    energy = formation_energy(formation, rotated, leader_heading)
    assert energy.potential_energy == pytest.approx(0.0, abs=1e-20)
    assert energy.torsional_energy == pytest.approx(2 * 0.5 * 3.0 * 0.2 ** 2)
    assert orientation_error(formation, rotated, leader_heading) == pytest.approx(0.2)


def test_energy_known_values_per_edge():
    formation = preset('wedge3')
    positions = formation.world_positions(0.0, 0.0, 0.0)
    positions['f1'] = (positions['f1'][0] - 1.0, positions['f1'][1])
    energy = formation_energy(formation, positions, 0.0)
    by_pair = {frozenset((e.a, e.b)): e for e in energy.edges}
    edge = by_pair[frozenset(('f1', 'f2'))]
    expected_length = math.hypot(1.0, 5.0)
    assert edge.length == pytest.approx(expected_length)
    assert edge.free_length_error == pytest.approx(5.0 - expected_length)
    assert edge.potential_energy == pytest.approx(0.5 * (5.0 - expected_length) ** 2)
    assert energy.potential_energy == pytest.approx(sum(e.potential_energy for e in energy.edges))


def two_body_energy(state, k, rest, mass):
    r1, r2, v1, v2 = state[0:2], state[2:4], state[4:6], state[6:8]
    return (0.5 * mass * (v1 @ v1 + v2 @ v2)
            + 0.5 * k * (np.linalg.norm(r2 - r1) - rest) ** 2)


def two_body_dynamics(t, state, u, params):
    k, c, rest, mass = params
    r1, r2, v1, v2 = state[0:2], state[2:4], state[4:6], state[6:8]
    rate = length_rate(r2 - r1, v1, v2)
    f1 = linear_spring_force(k, r2 - r1, rest) + damper_force(c, r2 - r1, rate)
    f2 = linear_spring_force(k, r1 - r2, rest) + damper_force(c, r1 - r2, rate)
    return np.concatenate([v1, v2, f1 / mass, f2 / mass])


def relative_energy(t, k, c, rest, mass, stretch, rate):
    """
    Return the closed form of the pair's relative energy ½ mu x'^2 + ½ k x^2 at ``t``.

    Along the edge, x = |L| - DL obeys mu x'' + c x' + k x = 0 with the reduced mass
    mu = m / 2 (the spring and the damper act on both bodies): an underdamped oscillator,
    x = e^(-g t) (x0 cos(w t) + (v0 + g x0) / w sin(w t)), g = c / (2 mu),
    w = sqrt(k / mu - g^2).
    """
    mu = 0.5 * mass
    g = c / (2.0 * mu)
    w = math.sqrt(k / mu - g ** 2)
    a, b = stretch, (rate + g * stretch) / w
    decay = np.exp(-g * t)
    x = decay * (a * np.cos(w * t) + b * np.sin(w * t))
    v = decay * ((b * w - g * a) * np.cos(w * t) - (a * w + g * b) * np.sin(w * t))
    return 0.5 * mu * v ** 2 + 0.5 * k * x ** 2


@pytest.mark.parametrize('damping', [0.0, 0.2, 1.0])
def test_two_body_spring_damper_energy(damping):
    params = (1.0, damping, 5.0, 75.0)
    # Motion along the edge only: no angular momentum, which no spring or damper can take.
    direction = np.array([0.8, 0.6])
    state = np.concatenate([[0.0, 0.0], 7.0 * direction, 0.1 * direction, -0.3 * direction])
    energies = [two_body_energy(state, 1.0, 5.0, 75.0)]
    for k in range(12000):
        state = rk4_step(two_body_dynamics, k * 0.01, state, None, 0.01, params)
        energies.append(two_body_energy(state, 1.0, 5.0, 75.0))
    energies = np.array(energies)
    # Only the relative motion is damped: the centre of mass keeps its velocity, -0.1 d,
    # and so its kinetic energy, ½ (2 m) 0.1^2.
    centre = 0.5 * (state[4:6] + state[6:8])
    assert_allclose(centre, -0.1 * direction, atol=1e-12)
    translation = 0.5 * 2 * 75.0 * 0.1 ** 2
    relative = energies - translation
    # Stretched 2 m, the edge closing at 0.4 m/s: the closed form at every step.
    t = 0.01 * np.arange(energies.size)
    expected = relative_energy(t, 1.0, damping, 5.0, 75.0, 2.0, -0.4)
    assert expected[0] == pytest.approx(0.5 * 37.5 * 0.4 ** 2 + 0.5 * 2.0 ** 2)
    assert_allclose(relative, expected, rtol=1e-6, atol=1e-9 * expected[0])
    if damping == 0.0:
        assert np.max(np.abs(energies / energies[0] - 1.0)) < 1e-6
    else:
        assert np.all(np.diff(energies) <= 1e-12)
        # The envelope e^(-c t / mu) after 120 s: 0.53 of it left at c = 0.2, 0.04 at 1.0.
        assert relative[-1] < (0.6 if damping < 1.0 else 0.05) * relative[0]
