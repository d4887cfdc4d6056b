"""The front-steered vehicle model: closed forms, conservation laws and limits."""

import dataclasses
import math

from cfc_core import model
from cfc_core.parameters import load_vehicle_parameters, VehicleParameters
import numpy as np
from numpy.testing import assert_allclose
import pytest

DT = 0.01
DEFAULT = VehicleParameters()
FRICTIONLESS = dataclasses.replace(DEFAULT, friction_coefficient=0.0)


def run(x, seconds, params, throttle, steering):
    """Step ``seconds`` under commands that may be callables of the time."""
    t = 0.0
    states = [x]
    for _ in range(int(round(seconds / DT))):
        f = throttle(t, x) if callable(throttle) else throttle
        phi = steering(t, x) if callable(steering) else steering
        x, _, _ = model.step(x, f, phi, DT, params, t)
        t += DT
        states.append(x)
    return np.array(states)


def test_defaults_are_table_5_1_and_spec():
    assert DEFAULT.mass == 75.0
    assert DEFAULT.wheelbase == 1.0
    assert DEFAULT.max_throttle_force == 50.0
    assert DEFAULT.max_speed == 5.0
    assert DEFAULT.friction_coefficient == 0.2
    assert math.degrees(DEFAULT.max_steering_angle) == pytest.approx(30.0)
    assert DEFAULT.izz == pytest.approx(75.0 * (1.0 + 0.36) / 12.0)
    assert DEFAULT.min_turning_radius == pytest.approx(math.sqrt(3.0))
    assert DEFAULT.terminal_speed == pytest.approx(10.0 / 3.0)


def test_generalized_mass_known_values_and_derivative():
    assert model.generalized_mass(0.0, DEFAULT) == DEFAULT.mass
    phi = 0.4
    tan2 = math.tan(phi) ** 2
    assert model.generalized_mass(phi, DEFAULT) == pytest.approx(
        75.0 + 75.0 * tan2 / 4.0 + DEFAULT.izz * tan2)
    # The analytic derivative against a central difference.
    h = 1e-6
    numeric = (model.generalized_mass(phi + h, DEFAULT)
               - model.generalized_mass(phi - h, DEFAULT)) / (2 * h)
    assert model.generalized_mass_derivative(phi, DEFAULT) == pytest.approx(numeric, rel=1e-8)
    assert model.generalized_mass_derivative(0.0, DEFAULT) == 0.0


@pytest.mark.parametrize('steering', [0.1, 0.3, -0.5])
def test_constant_steering_and_speed_gives_circle_of_radius_l_over_tan_phi(steering):
    speed = 2.0
    radius = DEFAULT.wheelbase / math.tan(steering)
    # Throttle that exactly balances the friction keeps the speed constant.
    throttle = model.friction_force(speed, DEFAULT)
    x0 = model.make_state(speed=speed, steering_angle=steering)
    lap = 2.0 * math.pi * abs(radius) / speed
    states = run(x0, lap, DEFAULT, throttle, steering)
    centre = np.array([0.0, radius])
    distance = np.hypot(states[:, 0] - centre[0], states[:, 1] - centre[1])
    assert np.max(np.abs(distance - abs(radius))) < 1e-3
    assert_allclose(states[:, model.SPEED], speed, rtol=1e-12)
    # After one lap (to the nearest step) it is back where it started.
    closing = abs(lap - round(lap / DT) * DT) * speed
    assert math.hypot(states[-1, 0], states[-1, 1]) < 1e-3 + closing


def test_generalized_momentum_is_conserved_while_steering_varies():
    # No force, no friction: d/dt(M V) = 0 although phi, and so M, keeps changing.
    x0 = model.make_state(speed=3.0)

    def steering(t, x):
        return 0.5 * math.sin(0.7 * t) + 0.2 * math.sin(2.3 * t)

    states = run(x0, 60.0, FRICTIONLESS, 0.0, steering)
    momentum = np.array([model.generalized_mass(s[model.STEER], FRICTIONLESS) * s[model.SPEED]
                         for s in states])
    assert np.ptp(states[:, model.STEER]) > 0.5  # the steering really did vary
    assert np.ptp(states[:, model.SPEED]) > 0.1  # so did the speed, as M changed
    assert np.max(np.abs(momentum / momentum[0] - 1.0)) < 1e-6


def test_friction_alone_decays_speed_exponentially():
    x0 = model.make_state(speed=4.0)
    states = run(x0, 20.0, DEFAULT, 0.0, 0.0)
    t = np.arange(len(states)) * DT
    expected = 4.0 * np.exp(-DEFAULT.friction_coefficient * t)
    assert_allclose(states[:, model.SPEED], expected, rtol=1e-4)


def test_full_throttle_reaches_terminal_speed():
    states = run(model.make_state(), 60.0, DEFAULT, 1e6, 0.0)  # clamped to 50 N
    assert states[-1, model.SPEED] == pytest.approx(50.0 / (0.2 * 75.0), rel=1e-4)
    # m V' = f - k_d m V from rest: V = f / (k_d m) (1 - e^(-k_d t)) all the way.
    t = np.arange(len(states)) * DT
    assert_allclose(states[:, model.SPEED], 50.0 / 15.0 * (1.0 - np.exp(-0.2 * t)),
                    rtol=1e-6, atol=1e-9)
    assert np.all(np.diff(states[:, model.SPEED]) >= 0.0)
    # It is a straight line along x.
    assert np.max(np.abs(states[:, model.Y])) == 0.0


def test_speed_cap_holds_without_friction():
    states = run(model.make_state(), 30.0, FRICTIONLESS, 50.0, 0.0)
    assert np.max(states[:, model.SPEED]) == DEFAULT.max_speed
    assert states[-1, model.SPEED] == DEFAULT.max_speed


def test_braking_stops_and_never_reverses():
    states = run(model.make_state(speed=3.0), 20.0, DEFAULT, -50.0, 0.0)
    speeds = states[:, model.SPEED]
    assert np.min(speeds) >= 0.0
    assert speeds[-1] == 0.0
    stopped = int(np.argmax(speeds == 0.0))
    # m V' = -f - k_d m V: V = (V0 + f / (k_d m)) e^(-k_d t) - f / (k_d m), zero at
    # t* = ln(1 + k_d m V0 / f) / k_d = 5 ln 1.9 = 3.209 s after
    # (V0 + f / (k_d m)) (1 - e^(-k_d t*)) / k_d - f t* / (k_d m) = 4.302 m.
    terminal = 50.0 / (0.2 * 75.0)
    t_stop = math.log(1.0 + 3.0 / terminal) / 0.2
    assert t_stop == pytest.approx(3.209, abs=1e-3)
    assert stopped == math.ceil(t_stop / DT)  # the first step that would reverse
    moving = np.arange(stopped) * DT
    assert_allclose(speeds[:stopped], (3.0 + terminal) * np.exp(-0.2 * moving) - terminal,
                    rtol=1e-6, atol=1e-9)
    distance = (3.0 + terminal) * (1.0 - math.exp(-0.2 * t_stop)) / 0.2 - terminal * t_stop
    assert distance == pytest.approx(4.302, abs=1e-3)
    assert states[-1, model.X] == pytest.approx(distance, abs=1e-3)
    # Once at rest it stays where it stopped: no creeping backwards under the brake.
    assert np.all(np.diff(states[:, model.X]) >= 0.0)
    assert np.ptp(states[stopped:, model.X]) == 0.0


def test_reverse_when_enabled():
    reverse = dataclasses.replace(DEFAULT, allow_reverse=True)
    states = run(model.make_state(), 10.0, reverse, -50.0, 0.0)
    # Friction opposes the motion backwards too: V = -f / (k_d m) (1 - e^(-k_d t)) and
    # x = -f / (k_d m) (t - (1 - e^(-k_d t)) / k_d): -2.882 m/s and -18.92 m after 10 s.
    terminal = 50.0 / (0.2 * 75.0)
    assert states[-1, model.SPEED] == pytest.approx(-terminal * (1.0 - math.exp(-2.0)),
                                                    rel=1e-6)
    assert states[-1, model.X] == pytest.approx(
        -terminal * (10.0 - (1.0 - math.exp(-2.0)) / 0.2), rel=1e-6)
    assert states[-1, model.X] == pytest.approx(-18.92, abs=0.01)


def test_steering_follows_a_step_at_exactly_the_rate_limit():
    states = run(model.make_state(speed=1.0), 1.0, DEFAULT, 0.0, 0.3)
    steer = states[:, model.STEER]
    rate = DEFAULT.max_steering_rate
    for k in range(len(steer)):
        assert steer[k] == pytest.approx(min(k * DT * rate, 0.3), abs=1e-12)


def test_steering_never_exceeds_its_limit_or_its_rate():
    rng = np.random.default_rng(7)
    commands = rng.uniform(-3.0, 3.0, size=2000)
    x = model.make_state(speed=2.0)
    previous = x[model.STEER]
    for command in commands:
        x, _, rate = model.step(x, 10.0, command, DT, DEFAULT)
        assert abs(x[model.STEER]) <= DEFAULT.max_steering_angle
        assert abs(rate) <= DEFAULT.max_steering_rate
        assert abs(x[model.STEER] - previous) <= DEFAULT.max_steering_rate * DT + 1e-15
        previous = x[model.STEER]


@pytest.mark.parametrize('kind', [np.array, list])  # list: the vehicle's unrolled sums
def test_rk4_is_fourth_order(kind):
    # Halving the step shrinks the global error about 16 times.
    x0 = kind(model.make_state(speed=2.0).tolist())
    u = (20.0, 0.3)

    def integrate(dt, seconds=1.0):
        x = x0
        for k in range(int(round(seconds / dt))):
            x = model.rk4_step(model.vehicle_dynamics, k * dt, x, u, dt, DEFAULT)
        return np.array(x)

    reference = integrate(1e-4)
    errors = [np.max(np.abs(integrate(dt) - reference)) for dt in (0.1, 0.05)]
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_rk4_of_five_floats_unrolled_is_the_loops_to_the_bit():
    generator = np.random.default_rng(3)
    for _ in range(500):
        x = generator.uniform([-50, -50, -3, 0, -0.5], [50, 50, 3, 3, 0.5]).tolist()
        u = tuple(generator.uniform([-60, -0.6], [60, 0.6]).tolist())
        # the vehicle's own (typed, its parameters read once), the unrolled sums of any
        # dynamics (the same law behind another function), and the loop
        vehicle = model.rk4_step(model.vehicle_dynamics, 0.3, x, u, 0.01, DEFAULT)
        unrolled = model.rk4_step(lambda *args: model.vehicle_dynamics(*args), 0.3, x, u,
                                  0.01, DEFAULT)
        loop = model.rk4_step(model.vehicle_dynamics, 0.3, tuple(x), u, 0.01, DEFAULT)
        assert type(vehicle) is list and type(unrolled) is list
        assert vehicle == unrolled == loop


def test_at_rest_with_zero_input_nothing_moves():
    x = model.make_state(x=1.0, y=2.0, yaw=0.5)
    x_next, throttle, rate = model.step(x, 0.0, 0.0, DT, DEFAULT)
    assert_allclose(x_next, x, atol=0.0)
    assert throttle == 0.0 and rate == 0.0


@pytest.mark.parametrize('field, value, message', [
    # One message form, from the range each field declares (its ROS parameter's range).
    ('mass', 0.0, r'^mass must be a finite number in \[0.001, 100000\], not 0.0$'),
    ('mass', -1.0, r'^mass must be a finite number in \[0.001, 100000\], not -1.0$'),
    ('mass', 2e5, r'^mass must be a finite number in \[0.001, 100000\], not 200000.0$'),
    ('wheelbase', 0.0, r'^wheelbase must be a finite number in \[0.001, 100\], not 0.0$'),
    ('max_throttle_force', 0.0,
     r'^max_throttle_force must be a finite number in \[1e-06, 1e\+06\], not 0.0$'),
    ('max_speed', -5.0, r'^max_speed must be a finite number in \[1e-06, 100\], not -5.0$'),
    ('max_steering_angle', math.pi / 2, 'max_steering_angle must be below pi/2'),
    ('max_steering_angle', 2.0, 'max_steering_angle must be below pi/2'),
    ('max_steering_rate', 0.0,
     r'^max_steering_rate must be a finite number in \[1e-06, 100\], not 0.0$'),
    ('friction_coefficient', -0.1,
     r'^friction_coefficient must be a finite number in \[0, 100\], not -0.1$'),
    ('yaw_inertia', 1e8,
     r'^yaw_inertia must be a finite number in \[0, 1e\+07\], not 100000000.0$'),
    ('mass', math.nan, r'^mass must be a finite number in \[0.001, 100000\], not nan$'),
    ('wheelbase', math.inf, r'^wheelbase must be a finite number in \[0.001, 100\], not inf$'),
    ('mass', '75', r"^mass must be a finite number in \[0.001, 100000\], not '75'$"),
    ('allow_reverse', 1, 'allow_reverse must be true or false'),
])
def test_invalid_parameters_are_refused_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        VehicleParameters(**{field: value})


def test_unknown_parameter_is_refused():
    with pytest.raises(ValueError, match="unknown vehicle parameter 'mas'"):
        VehicleParameters.from_mapping({'mas': 75.0})


def test_config_file_holds_the_defaults(tmp_path):
    import os
    path = os.path.join(os.path.dirname(__file__), '..', 'config', 'vehicle.yaml')
    assert load_vehicle_parameters(path) == DEFAULT
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    mass: 75\n    wheel_base: 1.0\n')
    with pytest.raises(ValueError, match=r"bad.yaml: unknown vehicle parameter 'wheel_base'"):
        load_vehicle_parameters(str(bad))
    bad.write_text('/**:\n  ros__parameters: [1, 2\n')
    with pytest.raises(ValueError, match=r'bad.yaml: malformed YAML \(line \d+\)'):
        load_vehicle_parameters(str(bad))
    with pytest.raises(ValueError, match='cannot read'):
        load_vehicle_parameters(str(tmp_path / 'missing.yaml'))


def test_real_time_ticks_keep_the_vehicle_on_its_grid_of_whole_steps():
    from cfc_core.vehicle_core import VehicleCore
    step = 10_000_000
    core = VehicleCore(VehicleParameters(), 0.0, 0.0, 0.0, dt_ns=step, command_timeout=0.2)
    start = 1_000_000_123
    assert core.follow_clock(start) == (True, 0)
    # Jittery ticks: 9.6 ms rounds up to a step, ahead of the clock; the tick 0.3 ms later
    # is early (no step), not a clock that went back; a 25 ms gap is three steps.
    instants = []
    for tick in (9_600_000, 9_900_000, 19_800_000, 44_700_000, 45_000_000):
        publish, skipped = core.follow_clock(start + tick)
        if publish:
            instants.append(core.t_ns - start)
        assert skipped == 0
    assert instants == [step, 2 * step, 4 * step]
    # A clock that went back by more than a step (a restarted /clock) starts again there.
    assert core.follow_clock(start) == (False, 0) and core.t_ns == start
