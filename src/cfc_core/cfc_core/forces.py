"""
The virtual spring and damper forces on a follower (SPEC section 4, seed eq. 4-29 ... 4-43).

Vectors are 2-D numpy arrays in the world frame. For follower i and neighbour j the edge
vector is L_ij = r_j - r_i, with L_hat = L_ij / |L_ij|. Each law is one function; an
edge of zero length has no direction, and every law returns zero force for it rather
than a NaN.
"""

from dataclasses import dataclass
import math

import numpy as np

ZERO = np.zeros(2)
# Below this edge length [m] the direction L_hat is taken as undefined.
MIN_LENGTH = 1e-9


def _unit(vector):
    length = math.hypot(vector[0], vector[1])
    if length < MIN_LENGTH:
        return None, length
    return vector / length, length


def rotate(vector, angle):
    """Return the 2-D ``vector`` turned counter-clockwise by ``angle`` [rad]."""
    cos_a, sin_a = math.cos(angle), math.sin(angle)
    return np.array([cos_a * vector[0] - sin_a * vector[1],
                     sin_a * vector[0] + cos_a * vector[1]])


def linear_spring_force(spring_constant, edge_vector, desired_length):
    """
    Return the linear spring force on vehicle i [N] (seed eq. 4-29).

    ``F = k (|L_ij| - DL_ij) L_hat``: a stretched spring pulls i toward j, a compressed
    one pushes it away.

    Parameters
    ----------
    spring_constant : float
        k_ij [N/m].
    edge_vector : numpy.ndarray
        L_ij = r_j - r_i [m].
    desired_length : float
        DL_ij [m].

    """
    unit, length = _unit(edge_vector)
    if unit is None:
        return ZERO.copy()
    return spring_constant * (length - desired_length) * unit


def torsional_angle(desired_direction, edge_vector):
    """
    Return the angle from the desired edge direction to the actual one [rad] (eq. 4-31).

    ``dtheta = atan2((u_d x L_hat) . k_hat, u_d . L_hat)``, in (-pi, pi], positive when
    the edge has turned counter-clockwise from where it should point.

    Parameters
    ----------
    desired_direction : numpy.ndarray
        u_d, unit vector of the desired edge direction, world frame.
    edge_vector : numpy.ndarray
        L_ij = r_j - r_i [m].

    """
    unit, _ = _unit(edge_vector)
    if unit is None:
        return 0.0
    cross = desired_direction[0] * unit[1] - desired_direction[1] * unit[0]
    dot = desired_direction[0] * unit[0] + desired_direction[1] * unit[1]
    return math.atan2(cross, dot)


def torsional_spring_force(torsional_constant, edge_vector, desired_direction):
    """
    Return the torsional spring force on vehicle i [N] and its angle [rad] (eq. 4-30).

    ``F = k_t dtheta / |L_ij| (k_hat x L_hat)``: perpendicular to the edge, moving i so
    that L_ij turns back toward u_d. (The seed's 4-35 writes L_hat for k_hat x L_hat; 4-39
    is the right form: SPEC section 4.)

    Parameters
    ----------
    torsional_constant : float
        k_t [N m/rad].
    edge_vector : numpy.ndarray
        L_ij = r_j - r_i [m].
    desired_direction : numpy.ndarray
        u_d, unit vector, world frame (the leader-frame direction turned by the leader's
        heading).

    Returns
    -------
    (numpy.ndarray, float)
        The force and dtheta.

    """
    unit, length = _unit(edge_vector)
    if unit is None:
        return ZERO.copy(), 0.0
    angle = torsional_angle(desired_direction, edge_vector)
    normal = np.array([-unit[1], unit[0]])  # k_hat x L_hat
    return torsional_constant * angle / length * normal, angle


def length_rate(edge_vector, velocity_i, velocity_j):
    """Return d|L_ij|/dt = L_hat . (v_j - v_i) [m/s]: positive while i and j separate."""
    unit, _ = _unit(edge_vector)
    if unit is None:
        return 0.0
    return float(unit @ (np.asarray(velocity_j) - np.asarray(velocity_i)))


def damper_force(damping, edge_vector, rate_of_length):
    """
    Return the damper force on vehicle i [N] (seed eq. 4-41, with the dissipative sign).

    ``F = c d|L_ij|/dt L_hat``: while the vehicles separate it pulls i toward j, while
    they close it pushes i away, so its power on the pair, -c (d|L|/dt)^2, is never
    positive. The seed's ``(|L_prev| - |L_cur|) / dt`` has the opposite sign, which feeds
    energy in (SPEC section 4).

    Parameters
    ----------
    damping : float
        c_ij [N s/m].
    edge_vector : numpy.ndarray
        L_ij = r_j - r_i [m].
    rate_of_length : float
        d|L_ij|/dt [m/s].

    """
    unit, _ = _unit(edge_vector)
    if unit is None:
        return ZERO.copy()
    return damping * rate_of_length * unit


@dataclass
class EdgeForces:
    """The three forces one edge puts on a follower, world frame [N]."""

    neighbour: str
    linear_spring: np.ndarray
    torsional_spring: np.ndarray
    damper: np.ndarray

    @property
    def total(self):
        return self.linear_spring + self.torsional_spring + self.damper


@dataclass
class FollowerForces:
    """Every edge's forces on one follower and their resultant (eq. 4-36, 4-40, 4-43)."""

    edges: list
    resultant: np.ndarray


def follower_forces(formation, follower, positions, velocities, leader_heading,
                    damping=True):
    """
    Return the forces of every edge and torsional spring on ``follower``.

    Parameters
    ----------
    formation : Formation
        The formation model.
    follower : str
        The follower the forces act on.
    positions : dict
        name -> world position (x, y) [m] of the follower and each of its neighbours.
    velocities : dict
        name -> world velocity (vx, vy) [m/s]; needed only when ``damping``.
    leader_heading : float
        The leader's heading [rad], which turns the torsional springs' desired directions.
    damping : bool
        Whether the dampers act.

    Returns
    -------
    FollowerForces
        One EdgeForces per edge of the follower, in the formation's edge order.

    """
    own = np.asarray(positions[follower], dtype=float)
    springs = {spring.reference: spring for spring in formation.torsional_springs_of(follower)}
    edges = []
    resultant = np.zeros(2)
    for edge in formation.edges_of(follower):
        neighbour = edge.other(follower)
        vector = np.asarray(positions[neighbour], dtype=float) - own
        linear = linear_spring_force(edge.spring_constant, vector, edge.desired_length)
        torsion = ZERO.copy()
        spring = springs.get(neighbour)
        if spring is not None:
            direction = rotate(spring.desired_direction, leader_heading)
            torsion, _ = torsional_spring_force(spring.constant, vector, direction)
        damper = ZERO.copy()
        if damping and edge.damping > 0.0:
            rate = length_rate(vector, velocities[follower], velocities[neighbour])
            damper = damper_force(edge.damping, vector, rate)
        forces = EdgeForces(neighbour, linear, torsion, damper)
        resultant += forces.total
        edges.append(forces)
    return FollowerForces(edges, resultant)
