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

Why a field and not a safety filter on the commands: the field is the law the
followers already obey for obstacles (one more term of the resultant that the
controller turns into throttle and steering, so the formation's law stays one sum of
forces, which `/formation_force` shows), it is zero beyond ``d_0`` (the seed's
experiments, whose bodies stay farther apart, are unchanged) and it needs no model of
the others' next commands. A filter (a control barrier function) would guarantee the
margin for a known model of every vehicle; this field makes contact costly, not
impossible: ``scripts/cfc-matrix``'s report measures the least clearance of every run.

The parameters are a formation's ``vehicle_repulsion`` (`RepulsionParameters`; gain 0
turns it off), set live like the spring constants (``formation.vehicle_repulsion.gain``,
``.sensing_range``, ``.min_clearance``).
"""

import math
from typing import NamedTuple

from .body import reach, separation
from .obstacles import RepulsionParameters

# The defaults, chosen by measurement (README, "No two vehicles touch"): zero at the
# seed's spacing (the bodies of a 5 m wedge are 3.8 m or more apart, so the seed's
# experiments are unchanged), and strong enough that the two followers squeezed through
# config/experiments/gate_straight.yaml's 4.8 m gate stay 0.5 m apart (0.34 m without
# it, 0.46 m at gain 1, 0.50 m at 3, 0.51 m at 5).
DEFAULT_VEHICLE_REPULSION = RepulsionParameters(gain=5.0, sensing_range=2.0,
                                                min_clearance=0.1)


class VehicleForce(NamedTuple):
    """The repulsion of one other vehicle on a follower: world frame [N], clearance [m]."""

    vehicle: str
    clearance: float
    force: tuple  # (x, y)
    potential: float  # U [J] of the pair


def _pairs_in_range(poses, first, vehicle, parameters):
    """Yield (other, clearance, n_hat of first) for every other vehicle within range."""
    # Two bodies whose reference points are farther apart than this cannot be in range.
    far = 2.0 * reach(vehicle) + parameters.sensing_range
    x, y, _ = pose = poses[first]
    for other, other_pose in poses.items():
        if other == first or math.hypot(other_pose[0] - x, other_pose[1] - y) >= far:
            continue
        gap, direction = separation(pose, other_pose, vehicle)
        if gap < parameters.sensing_range:
            yield other, gap, direction


def vehicle_repulsion(name, poses, vehicle, parameters):
    """
    Return the `VehicleForce` of every other vehicle within sensing range of ``name``.

    ``poses`` maps vehicle names (``name`` among them) to (x, y, yaw); every vehicle's
    body is ``vehicle``'s (`VehicleParameters`). Vehicles beyond the range, and every
    vehicle when the gain is 0, give no entry; the rest come in ``poses``' order.
    """
    if parameters.gain == 0.0:
        return ()
    forces = []
    for other, gap, (nx, ny) in _pairs_in_range(poses, name, vehicle, parameters):
        magnitude = parameters.magnitude(gap)
        forces.append(VehicleForce(other, gap, (magnitude * nx, magnitude * ny),
                                   parameters.potential(gap)))
    return tuple(forces)


def vehicle_energy(poses, followers, vehicle, parameters):
    """
    Return the repulsion potential [J]: U of every pair within range that holds a follower.

    Each pair counts once (the potential both its followers descend); a pair of a
    follower and the leader counts too (the follower alone is repelled).
    """
    if parameters.gain == 0.0:
        return 0.0
    wanted = set(followers)
    followers = [name for name in poses if name in wanted]
    total, seen = 0.0, set()
    for name in followers:
        seen.add(name)
        for other, gap, _ in _pairs_in_range(poses, name, vehicle, parameters):
            if other not in seen:
                total += parameters.potential(gap)
    return total
