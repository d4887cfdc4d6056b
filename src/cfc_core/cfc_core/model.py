"""
The front-steered (tricycle) vehicle model of SPEC section 2 (seed ch. 4, eq. 4-8, 4-13 ...).

State vector ``x`` (numpy array of 5 floats):

====  =========================  ======  ======================================
 idx   name                        unit    meaning
====  =========================  ======  ======================================
  0    ``X``      position x        m       rear-axle centre, world frame (map)
  1    ``Y``      position y        m       rear-axle centre, world frame (map)
  2    ``YAW``    heading theta     rad     counter-clockwise from world x (REP-103)
  3    ``SPEED``  speed V           m/s     of the rear-axle centre along the heading
  4    ``STEER``  steering phi      rad     front-wheel angle, positive left
====  =========================  ======  ======================================

Input vector ``u`` (2 floats), held constant over one step:

- ``u[0]``: throttle force f [N] after saturation (`effective_throttle`);
- ``u[1]``: steering rate phi_dot [rad/s] after the rate limit (`steering_rate`).

The seed's Lagrange equations in x and y (4-24, 4-28) are integrated on the rolling
constraint, with the arc length as the coordinate (SPEC section 2):

    d/dt (M(phi) V) = f - f_friction,   f_friction = k_d m V
    x_dot = V cos(theta),  y_dot = V sin(theta),  theta_dot = V tan(phi) / L   (4-8)
    M(phi) = m + m tan^2(phi) / 4 + Izz tan^2(phi) / L^2                        (4-14)

Saturation and rate limits are separate named functions; `step` applies them around one
fourth-order Runge-Kutta step (`rk4_step`), the only integrator of the project.
"""

import math
from typing import Tuple

import numpy as np

X, Y, YAW, SPEED, STEER = range(5)
STATE_NAMES = ('x', 'y', 'yaw', 'speed', 'steering_angle')


def make_state(x=0.0, y=0.0, yaw=0.0, speed=0.0, steering_angle=0.0):
    """Return a state vector from named components (units as in the module table)."""
    return np.array([x, y, yaw, speed, steering_angle], dtype=float)


# The law on plain floats, typed: compiled (setup.py), its arithmetic is C's on doubles,
# the operations and their order Python's, so the results are the same to the bit.
def _masses(tan_phi: float, mass: float, izz: float,
            wheelbase: float) -> Tuple[float, float]:
    """Return (M(phi), dM/dphi) from tan(phi): M = m + a t^2, M' = 2 a t (1 + t^2)."""
    a = mass / 4.0 + izz / wheelbase ** 2
    square = tan_phi * tan_phi
    return mass + a * square, 2.0 * a * tan_phi * (1.0 + square)


def _derivative(yaw: float, speed: float, steer: float, throttle: float, steer_rate: float,
                mass: float, izz: float, wheelbase: float,
                friction: float) -> Tuple[float, float, float, float, float]:
    """`vehicle_dynamics` of floats; ``friction``: the friction coefficient k_d."""
    tan_phi = math.tan(steer)
    inertia, inertia_derivative = _masses(tan_phi, mass, izz, wheelbase)
    speed_rate = (throttle - _friction(friction, mass, speed)
                  - inertia_derivative * steer_rate * speed) / inertia
    return (speed * math.cos(yaw), speed * math.sin(yaw), speed * tan_phi / wheelbase,
            speed_rate, steer_rate)


def generalized_mass(steering_angle, params):
    """
    Return M(phi) = m + m tan^2(phi) / 4 + Izz tan^2(phi) / L^2 [kg] (seed eq. 4-14).

    The kinetic energy of the vehicle is 1/2 M(phi) V^2.
    """
    return _masses(math.tan(steering_angle), params.mass, params.izz, params.wheelbase)[0]


def generalized_mass_derivative(steering_angle, params):
    """Return dM/dphi = (m/2 + 2 Izz / L^2) tan(phi) / cos^2(phi) [kg/rad]."""
    return _masses(math.tan(steering_angle), params.mass, params.izz, params.wheelbase)[1]


def friction_force(speed, params):
    """Return the viscous friction force k_d m V [N], opposing the motion."""
    return _friction(params.friction_coefficient, params.mass, float(speed))


def _friction(coefficient: float, mass: float, speed: float) -> float:
    return coefficient * mass * speed


def vehicle_dynamics(t, x, u, params):
    """
    Return the state derivative x_dot = f(t, x, u, params) of the tricycle model.

    Parameters
    ----------
    t : float
        Time [s]; the model is time-invariant.
    x : numpy.ndarray
        State (x, y, theta, V, phi), see the module table.
    u : sequence of float
        Input (f [N], phi_dot [rad/s]).
    params : VehicleParameters
        The vehicle.

    Returns
    -------
    tuple of float
        (x_dot, y_dot, theta_dot, V_dot, phi_dot). V_dot solves
        M V_dot + M'(phi) phi_dot V = f - f_friction.

    """
    throttle, steer_rate = u
    return _derivative(x[YAW], x[SPEED], x[STEER], throttle, steer_rate, params.mass,
                       params.izz, params.wheelbase, params.friction_coefficient)


def rk4_step(dynamics, t, x, u, dt, params):
    """
    Advance ``x`` by one classical fourth-order Runge-Kutta step of ``dt`` seconds.

    ``x`` is a sequence of floats or a numpy array (the result is of the same kind, and
    so are the states ``dynamics`` is called with); ``dynamics(t, x, u, params)`` returns
    a sequence of the same length. The arithmetic runs element by element on floats:
    the vehicle's five states are too few for numpy's per-call cost to pay.
    """
    half = dt / 2.0
    if type(x) is list and len(x) == 5:  # the vehicle's state: the same sums, unrolled
        return _rk4_step_5(dynamics, t, x, u, dt, half, params)
    kind = np.array if isinstance(x, np.ndarray) else list
    k1 = dynamics(t, x, u, params)
    k2 = dynamics(t + half, kind([a + half * b for a, b in zip(x, k1)]), u, params)
    k3 = dynamics(t + half, kind([a + half * b for a, b in zip(x, k2)]), u, params)
    k4 = dynamics(t + dt, kind([a + dt * b for a, b in zip(x, k3)]), u, params)
    sixth = dt / 6.0
    return kind([a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)])


def _rk4_step_5(dynamics, t, x, u, dt, half, params):
    """`rk4_step` of a list of five floats: each element's arithmetic as the loop's."""
    if dynamics is vehicle_dynamics:  # the vehicle's: on floats, the parameters read once
        return list(_rk4_vehicle(x[0], x[1], x[2], x[3], x[4], u[0], u[1], dt, half,
                                 params.mass, params.izz, params.wheelbase,
                                 params.friction_coefficient))
    x0, x1, x2, x3, x4 = x
    a0, a1, a2, a3, a4 = dynamics(t, x, u, params)
    b0, b1, b2, b3, b4 = dynamics(t + half, [x0 + half * a0, x1 + half * a1, x2 + half * a2,
                                             x3 + half * a3, x4 + half * a4], u, params)
    c0, c1, c2, c3, c4 = dynamics(t + half, [x0 + half * b0, x1 + half * b1, x2 + half * b2,
                                             x3 + half * b3, x4 + half * b4], u, params)
    d0, d1, d2, d3, d4 = dynamics(t + dt, [x0 + dt * c0, x1 + dt * c1, x2 + dt * c2,
                                           x3 + dt * c3, x4 + dt * c4], u, params)
    sixth = dt / 6.0
    return [x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
            x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
            x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
            x4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4)]


def _rk4_vehicle(x0: float, x1: float, x2: float, x3: float, x4: float, throttle: float,
                 steer_rate: float, dt: float, half: float, mass: float, izz: float,
                 wheelbase: float,
                 friction: float) -> Tuple[float, float, float, float, float]:
    """`_rk4_step_5` of `vehicle_dynamics` (time-invariant: no t), on floats."""
    a0, a1, a2, a3, a4 = _derivative(x2, x3, x4, throttle, steer_rate, mass, izz, wheelbase,
                                     friction)
    b0, b1, b2, b3, b4 = _derivative(x2 + half * a2, x3 + half * a3, x4 + half * a4, throttle,
                                     steer_rate, mass, izz, wheelbase, friction)
    c0, c1, c2, c3, c4 = _derivative(x2 + half * b2, x3 + half * b3, x4 + half * b4, throttle,
                                     steer_rate, mass, izz, wheelbase, friction)
    d0, d1, d2, d3, d4 = _derivative(x2 + dt * c2, x3 + dt * c3, x4 + dt * c4, throttle,
                                     steer_rate, mass, izz, wheelbase, friction)
    sixth = dt / 6.0
    return (x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
            x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
            x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
            x4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4))


def clamp(value, low, high):
    """Return ``value`` limited to [low, high]."""
    return min(max(value, low), high)


def saturate_throttle(throttle_force, params):
    """Limit a commanded throttle force to [-f_max, f_max] [N]."""
    return clamp(throttle_force, -params.max_throttle_force, params.max_throttle_force)


def effective_throttle(throttle_force, speed, params):
    """
    Return the force that acts during a step [N], from a saturated throttle force.

    Without reverse, a negative force is a brake: it acts only while the vehicle moves
    forward, so a vehicle at rest stays at rest instead of creeping backwards.
    """
    if not params.allow_reverse and throttle_force < 0.0 and speed <= 0.0:
        return 0.0
    return throttle_force


def saturate_steering(steering_angle, params):
    """Limit a commanded steering angle to [-phi_max, phi_max] [rad]."""
    return clamp(steering_angle, -params.max_steering_angle, params.max_steering_angle)


def steering_rate(steering_command, steering_angle, dt, params):
    """
    Return the steering rate [rad/s] that moves phi toward the command over one step.

    The command is first limited to the steering range; the rate is the one that would
    reach it in ``dt``, limited to the steering-rate limit.
    """
    target = saturate_steering(steering_command, params)
    return clamp((target - steering_angle) / dt,
                 -params.max_steering_rate, params.max_steering_rate)


def limit_speed(speed, params):
    """Limit V to [0, V_max], or [-V_max, V_max] with reverse enabled [m/s]."""
    low = -params.max_speed if params.allow_reverse else 0.0
    return clamp(speed, low, params.max_speed)


def step(x, throttle_command, steering_command, dt, params, t=0.0):
    """
    Advance the vehicle by one step of ``dt`` seconds under a held command.

    Parameters
    ----------
    x : list of float or numpy.ndarray
        State (x, y, theta, V, phi) at the start of the step.
    throttle_command : float
        Commanded throttle force [N]; negative brakes. Clamped to the force limit.
    steering_command : float
        Commanded steering angle [rad]; clamped to the steering limit and followed at
        the steering-rate limit.
    dt : float
        Step [s] (10 ms in the seed's simulator).
    params : VehicleParameters
        The vehicle.
    t : float
        Time at the start of the step [s].

    Returns
    -------
    (list or numpy.ndarray, float, float)
        The state at the end of the step (of the kind of ``x``), the force that acted
        [N], and the steering rate that acted [rad/s].

    """
    throttle = effective_throttle(saturate_throttle(throttle_command, params), x[SPEED], params)
    rate = steering_rate(steering_command, x[STEER], dt, params)
    x_next = rk4_step(vehicle_dynamics, t, x, (throttle, rate), dt, params)
    # phi is linear in time over the step: set it exactly, so it never leaves its limits
    # through rounding.
    x_next[STEER] = saturate_steering(x[STEER] + rate * dt, params)
    x_next[SPEED] = limit_speed(x_next[SPEED], params)
    x_next[YAW] = math.remainder(x_next[YAW], 2.0 * math.pi)
    return x_next, throttle, rate
