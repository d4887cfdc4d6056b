"""
The virtual spring and damper forces on a follower (SPEC section 4, seed eq. 4-29 ... 4-43).

Vectors are 2-D, world frame: numpy arrays for the single laws, (x, y) pairs of floats in
`follower_forces`. For follower i and neighbour j the edge
vector is L_ij = r_j - r_i, with L_hat = L_ij / |L_ij|. Each law is one function; an
edge of zero length has no direction, and every law returns zero force for it rather
than a NaN.
"""

from dataclasses import dataclass
import math
from typing import Any, Tuple

import numpy as np

from ._mypyc import mypyc_attr

ZERO = np.zeros(2)
# Below this edge length [m] the direction L_hat is taken as undefined.
MIN_LENGTH = 1e-9

# Each law is written once, on plain floats (the edge vector's components ex, ey), so the
# closed loop pays no numpy overhead on 2-vectors; the public functions below return
# numpy arrays of the same values. The laws are typed: compiled (setup.py), their
# arithmetic is C's on doubles, in Python's order, so the results are the same to the bit;
# the public functions hand them floats (of numpy's numbers too).


def rotate_xy(x, y, angle):
    """Return (x, y) turned counter-clockwise by ``angle`` [rad], as floats."""
    return _rotate(float(x), float(y), float(angle))


def _rotate(x: float, y: float, angle: float) -> Tuple[float, float]:
    cos_a, sin_a = math.cos(angle), math.sin(angle)
    return cos_a * x - sin_a * y, sin_a * x + cos_a * y


def _linear(spring_constant: float, ex: float, ey: float,
            desired_length: float) -> Tuple[float, float]:
    length = math.hypot(ex, ey)
    if length < MIN_LENGTH:
        return 0.0, 0.0
    scale = spring_constant * (length - desired_length) / length
    return scale * ex, scale * ey


def torsional_angle_xy(dx, dy, ex, ey):
    """Return `torsional_angle` of the direction (dx, dy) and the edge (ex, ey), floats."""
    return _angle(float(dx), float(dy), float(ex), float(ey))


def _angle(dx: float, dy: float, ex: float, ey: float) -> float:
    length = math.hypot(ex, ey)
    if length < MIN_LENGTH:
        return 0.0
    ux, uy = ex / length, ey / length
    return math.atan2(dx * uy - dy * ux, dx * ux + dy * uy)


def _torsional(torsional_constant: float, ex: float, ey: float, dx: float,
               dy: float) -> Tuple[float, float, float]:
    length = math.hypot(ex, ey)
    if length < MIN_LENGTH:
        return 0.0, 0.0, 0.0
    angle = _angle(dx, dy, ex, ey)
    ux, uy = ex / length, ey / length
    scale = torsional_constant * angle / length
    return -scale * uy, scale * ux, angle  # along k_hat x L_hat = (-uy, ux)


def _rate(ex: float, ey: float, vix: float, viy: float, vjx: float, vjy: float) -> float:
    length = math.hypot(ex, ey)
    if length < MIN_LENGTH:
        return 0.0
    return (ex * (vjx - vix) + ey * (vjy - viy)) / length


def _damper(damping: float, ex: float, ey: float,
            rate_of_length: float) -> Tuple[float, float]:
    length = math.hypot(ex, ey)
    if length < MIN_LENGTH:
        return 0.0, 0.0
    scale = damping * rate_of_length / length
    return scale * ex, scale * ey


def rotate(vector, angle):
    """Return the 2-D ``vector`` turned counter-clockwise by ``angle`` [rad]."""
    return np.array(rotate_xy(vector[0], vector[1], angle))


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
    return np.array(_linear(float(spring_constant), float(edge_vector[0]),
                            float(edge_vector[1]), float(desired_length)))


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
    return torsional_angle_xy(desired_direction[0], desired_direction[1], edge_vector[0],
                              edge_vector[1])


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
    fx, fy, angle = _torsional(float(torsional_constant), float(edge_vector[0]),
                               float(edge_vector[1]), float(desired_direction[0]),
                               float(desired_direction[1]))
    return np.array([fx, fy]), angle


def length_rate(edge_vector, velocity_i, velocity_j):
    """Return d|L_ij|/dt = L_hat . (v_j - v_i) [m/s]: positive while i and j separate."""
    return _rate(float(edge_vector[0]), float(edge_vector[1]), float(velocity_i[0]),
                 float(velocity_i[1]), float(velocity_j[0]), float(velocity_j[1]))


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
    return np.array(_damper(float(damping), float(edge_vector[0]), float(edge_vector[1]),
                            float(rate_of_length)))


@mypyc_attr(native_class=False)
@dataclass
class EdgeForces:
    """The three forces one edge puts on a follower, world frame [N], as (x, y) pairs."""

    neighbour: str
    linear_spring: tuple
    torsional_spring: tuple
    damper: tuple

    @property
    def total(self) -> Any:
        return (self.linear_spring[0] + self.torsional_spring[0] + self.damper[0],
                self.linear_spring[1] + self.torsional_spring[1] + self.damper[1])


@mypyc_attr(native_class=False)
@dataclass
class FollowerForces:
    """
    Every edge's forces on one follower and their resultant (eq. 4-36, 4-40, 4-43).

    ``obstacles`` holds the obstacles' repulsion (`cfc_core.obstacles.ObstacleForce`),
    ``vehicles`` the other vehicles' (`cfc_core.vehicle_repulsion.VehicleForce`); the
    resultant includes both (`with_repulsion`).
    """

    edges: list
    resultant: tuple  # (x, y) [N]
    obstacles: tuple = ()
    vehicles: tuple = ()

    def with_repulsion(self, obstacles=(), vehicles=()):
        """Return these forces with the obstacles' and vehicles' repulsion added."""
        if not obstacles and not vehicles:
            return self
        x, y = self.resultant
        for entry in (*obstacles, *vehicles):
            x += entry.force[0]
            y += entry.force[1]
        return FollowerForces(self.edges, (x, y), self.obstacles + tuple(obstacles),
                              self.vehicles + tuple(vehicles))


def follower_forces(formation, follower, positions, velocities, leader_heading,
                    damping=True) -> Any:  # typed (its float locals compiled as such)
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
    own_x, own_y = positions[follower]
    x0: float = own_x
    y0: float = own_y
    springs = formation.springs_by_reference(follower)
    edges = []
    total_x: float = 0.0
    total_y: float = 0.0
    for edge in formation.edges_of(follower):
        neighbour = edge.other(follower)
        other_x, other_y = positions[neighbour]
        ex: float = other_x - x0
        ey: float = other_y - y0
        linear = _linear(edge.spring_constant, ex, ey, edge.desired_length)
        torsion = (0.0, 0.0)
        spring = springs.get(neighbour)
        if spring is not None:
            dx, dy = _rotate(spring.desired_direction[0], spring.desired_direction[1],
                             leader_heading)
            fx, fy, _ = _torsional(spring.constant, ex, ey, dx, dy)
            torsion = (fx, fy)
        damper = (0.0, 0.0)
        if damping and edge.damping > 0.0:
            vi, vj = velocities[follower], velocities[neighbour]
            damper = _damper(edge.damping, ex, ey, _rate(ex, ey, vi[0], vi[1], vj[0], vj[1]))
        total_x += linear[0] + torsion[0] + damper[0]
        total_y += linear[1] + torsion[1] + damper[1]
        edges.append(EdgeForces(neighbour, linear, torsion, damper))
    return FollowerForces(edges, (total_x, total_y))
