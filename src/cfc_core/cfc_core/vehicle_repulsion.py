"""
The followers' repulsion from the other vehicles' bodies: no two vehicles touch.

The springs keep the vehicles apart only while the formation holds its shape. Through a
gate narrower than the formation, in a change whose paths cross, or when a follower
that fell behind catches up, nothing else would. So every follower is also repelled by
the body of every other vehicle (the leader's and the other followers', not only its
spring neighbours') whose *body clearance* ``d`` is within the sensing range ``d_0``,
with the capped field the obstacles use (`cfc_core.obstacles`), on the clearance
between the two bodies' rectangles (`cfc_core.body.separation`)::

    F_i = k_v (1/d - 1/d_0) / d^2 n_hat_i       for d_min <= d < d_0
    F_i = F_i(d_min)                            for d < d_min (capped: always finite)
    F_i = 0                                     for d >= d_0
    U_ij = 1/2 k_v (1/d - 1/d_0)^2              for d_min <= d < d_0, 0 beyond d_0

``n_hat_i`` is the direction in which a translation of i's body raises the clearance
fastest, so ``F_i = -grad_i U_ij``: the pair's potential, counted once per pair that
holds a follower (the leader follows its path and is not repelled), is what the
monitor publishes as ``vehicle_energy``, apart from the springs' eq. 4-42.

As for obstacles, the force is taken at the anticipated clearance
``d - tau max(c_ij, 0)``, with ``c_ij = -(v_i - v_j) . n_hat_i`` the speed at which the
two bodies close (`RepulsionParameters.anticipated`; ``tau`` its ``lookahead``): a
follower turns away from another vehicle it is closing on before the field of the
poses would make it. Two vehicles driving alike (a formation that holds its shape)
close at 0: the field of their poses, as before; the potential stays that of the poses.

Why a field and not a safety filter on the commands: the field is the law the
followers already obey for obstacles (one more term of the resultant that the
controller turns into throttle and steering, so the formation's law stays one sum of
forces, which `/formation_force` shows), it is zero beyond ``d_0`` (the seed's
experiments, whose bodies stay farther apart, are unchanged) and it needs no model of
the others' next commands. The lookahead gives it the barrier condition's form,
``d_dot >= -(d - d*) / tau``, softly. A filter (a control barrier function on a known
model of every vehicle) would guarantee the margin; this field makes contact costly,
not impossible: ``scripts/cfc-matrix``'s report measures the least clearance of every
run.

The parameters are a formation's ``vehicle_repulsion`` (`RepulsionParameters`; gain 0
turns it off), set live like the spring constants (``formation.vehicle_repulsion.gain``,
``.sensing_range``, ``.min_clearance``, ``.lookahead``).
"""

import math
from typing import NamedTuple

import numpy as np

from .body import reach, separation
from .obstacles import RepulsionParameters

# The defaults, chosen by measurement (README, "No two vehicles touch"): zero at the
# seed's spacing (the bodies of a 5 m wedge are 3.8 m or more apart, so the seed's
# experiments are unchanged), and, with the lookahead of 1 s (obstacles' too), the two
# followers squeezed through config/experiments/gate_straight.yaml's 4.8 m gate stay
# 1.97 m apart (1.95 m without the vehicles' lookahead, 0.51 m without either, 0.34 m
# without the vehicles' repulsion).
DEFAULT_VEHICLE_REPULSION = RepulsionParameters(gain=5.0, sensing_range=2.0,
                                                min_clearance=0.1)


class VehicleForce(NamedTuple):
    """The repulsion of one other vehicle on a follower: world frame [N], clearance [m]."""

    vehicle: str
    clearance: float
    force: tuple  # (x, y)
    potential: float  # U [J] of the pair


def _pairs_in_range(poses, first, vehicle, parameters, others=None):
    """
    Yield (other, clearance, n_hat of first) for every other vehicle within range.

    ``others``: the names of a superset of the others within range, in ``poses``' order
    (None: every vehicle).
    """
    # Two bodies whose reference points are farther apart than this cannot be in range.
    far = 2.0 * reach(vehicle) + parameters.sensing_range
    x, y, _ = pose = poses[first]
    for other in poses if others is None else others:
        other_pose = poses[other]
        if other == first or math.hypot(other_pose[0] - x, other_pose[1] - y) >= far:
            continue
        gap, direction = separation(pose, other_pose, vehicle, parameters.sensing_range)
        if gap < parameters.sensing_range:
            yield other, gap, direction


def vehicle_repulsion(name, poses, vehicle, parameters, velocities=None):
    """
    Return the `VehicleForce` of every other vehicle that repels ``name``.

    ``poses`` maps vehicle names (``name`` among them) to (x, y, yaw); every vehicle's
    body is ``vehicle``'s (`VehicleParameters`). ``velocities`` maps names to (v_x, v_y)
    [m/s]: the force acts at the clearance anticipated from the pair's closing speed
    (`RepulsionParameters.anticipated`); None (or a name left out: at rest) gives the
    field of the poses alone. Vehicles that exert no force, and every vehicle when the
    gain is 0, give no entry; the rest come in ``poses``' order.
    """
    if parameters.gain == 0.0:
        return ()
    velocities = velocities or {}
    own_vx, own_vy = velocities.get(name, (0.0, 0.0))
    centres = 2.0 * reach(vehicle)  # the farthest two reference points of touching bodies
    x, y, _ = pose = poses[name]
    forces = []
    sensing, lookahead, rest = parameters.sensing_range, parameters.lookahead, (0.0, 0.0)
    for other, other_pose in poses.items():
        if other == name:
            continue
        other_vx, other_vy = velocities.get(other, rest)
        relative_x, relative_y = own_vx - other_vx, own_vy - other_vy
        # the pair closes no faster than its relative speed: no force beyond this
        # (`RepulsionParameters.reach`, written out: this loop runs for every pair)
        far = sensing + lookahead * math.hypot(relative_x, relative_y)
        if math.hypot(other_pose[0] - x, other_pose[1] - y) >= centres + far:
            continue
        gap, (nx, ny) = separation(pose, other_pose, vehicle, far)
        if gap >= far:
            continue
        closing = -(relative_x * nx + relative_y * ny)
        magnitude = parameters.magnitude(parameters.anticipated(gap, closing))
        if magnitude > 0.0:
            forces.append(VehicleForce(other, gap, (magnitude * nx, magnitude * ny),
                                       parameters.potential(gap)))
    return tuple(forces)


def vehicles_within_reach(poses, followers, vehicle, repulsions, fastest):
    """
    Return, per follower, a superset of the vehicles within its repulsion's reach.

    ``poses`` maps every vehicle to (x, y, ...); ``repulsions`` are the
    `RepulsionParameters` of every formation in force at some time; ``fastest`` [m/s] is
    the greatest speed of any vehicle now. Every pair at once (numpy), against a bound no
    pair in reach exceeds: two bodies' reach and the widest `RepulsionParameters.reach`
    at twice the fastest speed (the pair's closing speed is at most that). It also
    covers `vehicle_energy`'s range, which has no lookahead's share.
    """
    names = list(poses)
    bound = 2.0 * reach(vehicle) + max(r.reach(2.0 * fastest) for r in repulsions)
    bound = bound * (1.0 + 1e-9) + 1e-9  # rounding on the safe side
    xy = np.array([poses[name][:2] for name in names])
    apart = xy[:, None, :] - xy[None, :, :]
    near = np.einsum('ijk,ijk->ij', apart, apart) < bound * bound
    wanted = set(followers)
    return {name: {names[j] for j in np.flatnonzero(near[i])}
            for i, name in enumerate(names) if name in wanted}


def vehicle_energy(poses, followers, vehicle, parameters, within_reach=None):
    """
    Return the repulsion potential [J]: U of every pair within range that holds a follower.

    Each pair counts once (the potential both its followers descend); a pair of a
    follower and the leader counts too (the follower alone is repelled).
    ``within_reach`` maps each follower to a superset of the vehicles within its range
    (the direct engine's, `cfc_core.engine`); None: every vehicle is measured.
    """
    if parameters.gain == 0.0:
        return 0.0
    wanted = set(followers)
    followers = [name for name in poses if name in wanted]
    # The few candidates of each follower, put in poses' order (the sum's order, as when
    # every vehicle is measured), rather than every vehicle asked whether it is one.
    rank = None if within_reach is None else {name: i for i, name in enumerate(poses)}
    total, seen = 0.0, set()
    for name in followers:
        seen.add(name)
        others = None if rank is None else sorted(
            (other for other in within_reach[name] if other in rank), key=rank.__getitem__)
        for other, gap, _ in _pairs_in_range(poses, name, vehicle, parameters, others):
            if other not in seen:
                total += parameters.potential(gap)
    return total
