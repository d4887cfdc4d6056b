"""
The formation's stored energy and per-edge state (SPEC section 6, seed eq. 4-42).

    PE = sum over edges of 1/2 k_ij (DL_ij - |L_ij|)^2          (linear springs, 4-42)
    E_t = sum over torsional springs of 1/2 k_t dtheta^2         (kept apart, not in 4-42)
"""

from dataclasses import dataclass
import math

import numpy as np

from .forces import rotate, torsional_angle


@dataclass(frozen=True)
class EdgeState:
    """One edge's length [m], desired length [m], free-length error DL - |L| [m], energy [J]."""

    a: str
    b: str
    length: float
    desired_length: float
    free_length_error: float
    potential_energy: float


@dataclass(frozen=True)
class FormationEnergy:
    """The linear-spring energy of eq. 4-42 [J], the torsional energy [J], and the edges."""

    potential_energy: float
    torsional_energy: float
    edges: tuple


def formation_energy(formation, positions, leader_heading):
    """
    Return the formation's energy and the state of each edge.

    Parameters
    ----------
    formation : Formation
        The formation model.
    positions : dict
        name -> world position (x, y) [m] of every vehicle.
    leader_heading : float
        The leader's heading [rad], for the torsional springs' desired directions.

    """
    edges = []
    for edge in formation.edges:
        length = math.dist(positions[edge.a], positions[edge.b])
        error = edge.desired_length - length
        edges.append(EdgeState(edge.a, edge.b, length, edge.desired_length, error,
                               0.5 * edge.spring_constant * error ** 2))
    torsional = 0.0
    for spring in formation.torsional_springs:
        vector = np.subtract(positions[spring.reference], positions[spring.follower])
        angle = torsional_angle(rotate(spring.desired_direction, leader_heading), vector)
        torsional += 0.5 * spring.constant * angle ** 2
    return FormationEnergy(sum(edge.potential_energy for edge in edges), torsional,
                           tuple(edges))


def orientation_error(formation, positions, leader_heading):
    """
    Return the rotation of the formation's shape about the leader [rad], in (-pi, pi].

    The angle of the rotation about the leader that best maps the desired offsets of the
    followers (turned by the leader's heading) onto their actual offsets from the leader,
    in the least-squares sense: ``atan2(sum d_i x a_i, sum d_i . a_i)``. Zero when the
    shape points where the leader does; it grows when the shape rotates (seed,
    Preliminary Experiments: without torsional springs).
    """
    leader = np.asarray(positions[formation.leader], dtype=float)
    cross = dot = 0.0
    for name in formation.followers:
        desired = rotate(np.asarray(formation.positions[name], dtype=float), leader_heading)
        actual = np.asarray(positions[name], dtype=float) - leader
        cross += desired[0] * actual[1] - desired[1] * actual[0]
        dot += desired @ actual
    return math.atan2(cross, dot)
