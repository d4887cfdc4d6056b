"""
The vehicles' bodies as rectangles, and the clearance between two of them.

A body is the rectangle of `VehicleParameters`: along the heading from ``body_overhang``
behind the rear axle (the reference point) to ``body_overhang`` ahead of the front axle
(``wheelbase`` ahead of it), across ``body_width`` centred on the heading. The clearance
between two bodies is the distance between the rectangles when they are apart, and minus
their penetration depth when they overlap (the shortest translation that separates them),
so it is continuous and reaches 0 exactly where they touch.

`body_corners` and `clearance` work on arrays of instants at once (numpy), for the
analysis of whole runs. `separation` is the same clearance for one pair of poses, on
plain floats, with the direction in which moving the first body raises it: the
followers' repulsion from other vehicles (`cfc_core.vehicle_repulsion`) takes it at
every step, where numpy's overhead on 4 corners would cost more than the arithmetic.
`test/test_body.py` checks the two against each other.
"""

import math
from typing import List, Tuple

import numpy as np

# Corners in the body frame, in units of (length along, width across), counter-clockwise.
_UNIT = np.array([[0.0, -0.5], [1.0, -0.5], [1.0, 0.5], [0.0, 0.5]])


def body_corners(x, y, yaw, vehicle):
    """
    Return the corners of the body at poses (x, y, yaw), shape (..., 4, 2) [m].

    ``x``, ``y``, ``yaw`` are numbers or arrays of one shape (the reference point, the
    centre of the rear axle, and the heading); ``vehicle`` is a `VehicleParameters`.
    The corners go counter-clockwise from the rear right.
    """
    x, y, yaw = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, yaw)))
    length = vehicle.wheelbase + 2.0 * vehicle.body_overhang
    along = _UNIT[:, 0] * length - vehicle.body_overhang  # (4,)
    across = _UNIT[:, 1] * vehicle.body_width
    cos_yaw, sin_yaw = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    return np.stack([x[..., None] + cos_yaw * along - sin_yaw * across,
                     y[..., None] + sin_yaw * along + cos_yaw * across], axis=-1)


def clearance(corners_a, corners_b):
    """
    Return the clearance between two convex quadrilaterals at every instant [m].

    ``corners_a`` and ``corners_b`` have shape (..., 4, 2), counter-clockwise or
    clockwise. Apart: the smallest distance between them (in the plane the closest
    points of two disjoint convex polygons include a vertex of one, so it is the
    smallest vertex-to-edge distance either way). Overlapping (by the separating axis
    test on the four edge normals): minus the penetration depth, the shortest translation
    of one along those normals that separates them (where one projection holds the
    other, more than their overlap). The test needs rectangles of positive width:
    two bodies of no width that cross count as apart.
    """
    a = np.asarray(corners_a, dtype=float)
    b = np.asarray(corners_b, dtype=float)
    apart = np.minimum(_vertex_edge_distance(a, b), _vertex_edge_distance(b, a))
    overlap = np.full(apart.shape, np.inf)
    for polygon in (a, b):
        for k in (0, 1):  # a rectangle has two edge directions
            edge = polygon[..., k + 1, :] - polygon[..., k, :]
            normal = np.stack([-edge[..., 1], edge[..., 0]], axis=-1)
            norm = np.linalg.norm(normal, axis=-1)
            normal = normal / np.where(norm > 0.0, norm, 1.0)[..., None]
            pa = np.einsum('...kj,...j->...k', a, normal)
            pb = np.einsum('...kj,...j->...k', b, normal)
            # the shorter way out along this axis: A forward past B, or backward
            along = np.minimum(pb.max(-1) - pa.min(-1), pa.max(-1) - pb.min(-1))
            # an edge of no length (a body of no width) gives no axis
            overlap = np.minimum(overlap, np.where(norm > 0.0, along, np.inf))
    return np.where(overlap > 0.0, -overlap, apart)


def _vertex_edge_distance(points, polygon):
    """Smallest distance from each corner of ``points`` to each edge of ``polygon``."""
    start = polygon
    end = np.roll(polygon, -1, axis=-2)
    edge = end - start  # (..., 4, 2)
    # (..., point, edge, 2): from each edge's start to each point
    offset = points[..., :, None, :] - start[..., None, :, :]
    length2 = np.sum(edge ** 2, axis=-1)[..., None, :]
    along = np.clip(np.sum(offset * edge[..., None, :, :], axis=-1)
                    / np.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    nearest = offset - along[..., None] * edge[..., None, :, :]
    return np.min(np.hypot(nearest[..., 0], nearest[..., 1]), axis=(-2, -1))


def reach(vehicle):
    """Return how far the farthest point of a body is from its reference point [m]."""
    return math.hypot(vehicle.wheelbase + vehicle.body_overhang, 0.5 * vehicle.body_width)


def separation(pose_a, pose_b, vehicle, within=math.inf):
    """
    Return (clearance [m], (nx, ny)) of body A at ``pose_a`` from body B at ``pose_b``.

    Poses are (x, y, yaw) of the reference points; both bodies are ``vehicle``'s
    rectangle. The clearance is `clearance`'s: the distance between the bodies when
    apart, minus the penetration depth when they overlap. (nx, ny) is the unit vector in
    which a translation of A raises it fastest: from B's nearest point to A's when apart,
    along the shortest way out when they overlap or touch.

    On plain floats, for one pair at every step: the separating axis test on each
    body's two axes with each box's projection as its centre's plus its half extents',
    and, when apart, each corner of one against the other box in that box's frame (the
    closest points of two disjoint convex polygons include a vertex of one).

    ``within`` [m]: when the gap along one of the axes is already that much or more (the
    clearance is at least that gap), that gap and its axis are returned, and the corners
    are not searched: a caller that wants only the pairs nearer than ``within`` (the
    repulsion's range) learns that this one is not, in about half the time.
    """
    (xa, ya, yaw_a), (xb, yb, yaw_b) = pose_a, pose_b
    gap, nx, ny = _separation(xa, ya, yaw_a, xb, yb, yaw_b, -vehicle.body_overhang,
                              vehicle.wheelbase + vehicle.body_overhang,
                              0.5 * vehicle.body_width, within)
    return gap, (nx, ny)


# `separation` on floats, typed: compiled (setup.py), its arithmetic is C's on doubles in
# Python's order, the same to the bit. ``rear``, ``front``: the body's ends ahead of the
# reference point [m]; ``half``: its half width [m]. Returns (clearance, nx, ny).
def _separation(xa: float, ya: float, yaw_a: float, xb: float, yb: float, yaw_b: float,
                rear: float, front: float, half: float,
                within: float) -> Tuple[float, float, float]:
    half_length = 0.5 * (front - rear)
    middle = 0.5 * (front + rear)  # the box's centre ahead of the reference point
    ca, sa, cb, sb = math.cos(yaw_a), math.sin(yaw_a), math.cos(yaw_b), math.sin(yaw_b)
    # the boxes' centres
    mxa, mya, mxb, myb = xa + middle * ca, ya + middle * sa, xb + middle * cb, yb + middle * sb
    depth, axis_x, axis_y = math.inf, 1.0, 0.0
    # Each body's axes in the order of its edges from the rear right corner: across its
    # heading (the normal of a side, none for a body of no length), then back along it
    # (the normal of the front, none for a body of no width).
    axes: List[Tuple[float, float]] = []
    for cos_yaw, sin_yaw in ((ca, sa), (cb, sb)):
        if half_length > 0.0:
            axes.append((-sin_yaw, cos_yaw))
        if half > 0.0:
            axes.append((-cos_yaw, -sin_yaw))
    for nx, ny in axes:
        # each box's projection on n: its centre's, give or take its half extents'
        ra = half_length * abs(ca * nx + sa * ny) + half * abs(ca * ny - sa * nx)
        rb = half_length * abs(cb * nx + sb * ny) + half * abs(cb * ny - sb * nx)
        pa, pb = mxa * nx + mya * ny, mxb * nx + myb * ny
        # how far A must move along +n, or along -n, to clear B on this axis
        forward, backward = (pb + rb) - (pa - ra), (pa + ra) - (pb - rb)
        if min(forward, backward) < depth:
            depth = min(forward, backward)
            axis_x, axis_y = (nx, ny) if forward <= backward else (-nx, -ny)
    if depth > 0.0 or -depth >= within:  # overlapping, or certainly ``within`` apart
        return -depth, axis_x, axis_y
    # Apart or touching: each corner of one body against the other body, taken in that
    # body's frame, where it is the box [rear, front] x [-half, half]; the corner's
    # nearest point of it is the corner clamped to the box.
    best = math.inf  # squared distance
    ax = ay = bx = by = 0.0  # A's nearest point, B's
    corners = ((rear, -half), (front, -half), (front, half), (rear, half))
    # A's corners against B, then B's against A
    for x, y, c, s, ox, oy, oc, osin, flip in ((xa, ya, ca, sa, xb, yb, cb, sb, False),
                                               (xb, yb, cb, sb, xa, ya, ca, sa, True)):
        for u, v in corners:
            dx, dy = x + c * u - s * v - ox, y + s * u + c * v - oy
            lu, lv = oc * dx + osin * dy, oc * dy - osin * dx  # in the other's frame
            nu, nv = min(max(lu, rear), front), min(max(lv, -half), half)
            squared = (lu - nu) ** 2 + (lv - nv) ** 2
            if squared < best:
                corner_x, corner_y = ox + dx, oy + dy
                point_x, point_y = ox + oc * nu - osin * nv, oy + osin * nu + oc * nv
                best = squared
                if flip:
                    ax, ay, bx, by = point_x, point_y, corner_x, corner_y
                else:
                    ax, ay, bx, by = corner_x, corner_y, point_x, point_y
    distance = math.sqrt(best)
    if distance == 0.0:  # touching: the separating axis is the way out
        return 0.0, axis_x, axis_y
    return distance, (ax - bx) / distance, (ay - by) / distance
