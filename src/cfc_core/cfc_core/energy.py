"""
The formation's stored energy and per-edge state (SPEC section 6, seed eq. 4-42).

    PE = sum over edges of 1/2 k_ij (DL_ij - |L_ij|)^2          (linear springs, 4-42)
    E_t = sum over torsional springs of 1/2 k_t dtheta^2         (kept apart, not in 4-42)
"""

from dataclasses import dataclass
import math
from typing import Any, NamedTuple

from ._mypyc import mypyc_attr
from .forces import rotate_xy, torsional_angle_xy

# Bounds on `orientation_error` that tell a shape the torsional springs hold from one
# they let turn; the closed-loop tests and the matrix report both judge by them.
ORIENTATION_HELD = math.radians(10.0)  # held: the shape stays within this of its place
ORIENTATION_ROTATED = math.radians(90.0)  # rotated: a quarter turn, off its sides


class EdgeState(NamedTuple):  # (a tuple: made for every edge at every step)
    """One edge's length [m], desired length [m], free-length error DL - |L| [m], energy [J]."""

    a: str
    b: str
    length: float
    desired_length: float
    free_length_error: float
    potential_energy: float


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class FormationEnergy:
    """
    The linear-spring energy of eq. 4-42 [J], the torsional energy [J], and the edges.

    ``obstacle_energy`` is the followers' repulsion potential (`cfc_core.obstacles`),
    ``vehicle_energy`` that of the other vehicles (`cfc_core.vehicle_repulsion`), both
    kept apart from eq. 4-42 like the torsional energy.
    """

    potential_energy: float
    torsional_energy: float
    edges: tuple
    obstacle_energy: float = 0.0
    vehicle_energy: float = 0.0


def formation_energy(formation, positions, leader_heading, obstacle_energy=0.0,
                     vehicle_energy=0.0) -> Any:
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
    obstacle_energy, vehicle_energy : float
        The repulsion potentials [J] it carries beside (`FormationEnergy`).

    """
    edges = []
    for edge in formation.edges:
        length: float = math.dist(positions[edge.a], positions[edge.b])
        error: float = edge.desired_length - length
        edges.append(EdgeState(edge.a, edge.b, length, edge.desired_length, error,
                               0.5 * edge.spring_constant * error ** 2))
    torsional: float = 0.0
    for spring in formation.torsional_springs:
        reference, follower = positions[spring.reference], positions[spring.follower]
        dx, dy = rotate_xy(spring.desired_direction[0], spring.desired_direction[1],
                           leader_heading)
        angle: float = torsional_angle_xy(dx, dy, reference[0] - follower[0],
                                          reference[1] - follower[1])
        torsional += 0.5 * spring.constant * angle ** 2
    return FormationEnergy(sum(edge.potential_energy for edge in edges), torsional,
                           tuple(edges), obstacle_energy, vehicle_energy)


def orientation_fit(formation, positions, leader_heading):
    """
    Return the shape's rotation about the leader, how well it fits, each follow angle's error.

    A follower's follow-angle error is the angle from its desired offset from the leader
    (its place, turned by the leader's heading) to its actual offset, in (-pi, pi]: the
    seed's "orientation" of a follower (ch. 4, force modeling). The rotation is the angle
    that best maps the desired offsets onto the actual ones in the least-squares sense,
    ``atan2(sum d_i x a_i, sum d_i . a_i)``; the fit ``|sum (d_i x a_i, d_i . a_i)| /
    sum |d_i| |a_i|`` in [0, 1] is the length-weighted mean resultant of the followers'
    errors: 1 when they all turned alike (a rigid rotation), cos(phi) when two turned by
    +phi and -phi (a fold), 0 when they cancel.

    Returns
    -------
    tuple
        (rotation in (-pi, pi], fit, {follower: follow-angle error}).

    """
    leader_x, leader_y = positions[formation.leader][0], positions[formation.leader][1]
    cross = dot = weight = 0.0
    errors = {}
    for name in formation.followers:
        place = formation.positions[name]
        dx, dy = rotate_xy(float(place[0]), float(place[1]), leader_heading)
        ax, ay = positions[name][0] - leader_x, positions[name][1] - leader_y
        c, d = dx * ay - dy * ax, dx * ax + dy * ay
        cross += c
        dot += d
        weight += math.hypot(dx, dy) * math.hypot(ax, ay)
        errors[name] = math.atan2(c, d)
    fit = math.hypot(cross, dot) / weight if weight > 0.0 else 0.0
    return math.atan2(cross, dot), fit, errors


def orientation_error(formation, positions, leader_heading):
    """
    Return the rotation of the formation's shape about the leader [rad], in (-pi, pi].

    The angle of the rotation about the leader that best maps the desired offsets of the
    followers (turned by the leader's heading) onto their actual offsets from the leader,
    in the least-squares sense (`orientation_fit`). Zero when the shape points where the
    leader does; it grows when the shape rotates (seed, Preliminary Experiments: without
    torsional springs). Only meaningful while the fit is good: a folded shape has none.
    """
    return orientation_fit(formation, positions, leader_heading)[0]
