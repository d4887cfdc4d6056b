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


def _corners_xy(x, y, yaw, vehicle):
    """Return the four corners [(x, y)] of one body, counter-clockwise from rear right."""
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    rear = -vehicle.body_overhang
    front = vehicle.wheelbase + vehicle.body_overhang
    half = 0.5 * vehicle.body_width
    return [(x + cos_yaw * u - sin_yaw * v, y + sin_yaw * u + cos_yaw * v)
            for u, v in ((rear, -half), (front, -half), (front, half), (rear, half))]


def _nearest_on_segment(px, py, ax, ay, bx, by):
    """Return the point of segment a-b nearest to p."""
    ex, ey = bx - ax, by - ay
    length2 = ex * ex + ey * ey
    s = 0.0 if length2 == 0.0 else min(max(((px - ax) * ex + (py - ay) * ey) / length2,
                                           0.0), 1.0)
    return ax + s * ex, ay + s * ey


def _closest_points(first, second):
    """Return (distance, point of first, point of second) of two disjoint quadrilaterals."""
    best = (math.inf, None, None)
    for points, polygon, flip in ((first, second, False), (second, first, True)):
        for px, py in points:
            for k in range(4):
                (ax, ay), (bx, by) = polygon[k], polygon[(k + 1) % 4]
                qx, qy = _nearest_on_segment(px, py, ax, ay, bx, by)
                distance = math.hypot(px - qx, py - qy)
                if distance < best[0]:
                    best = (distance, (qx, qy), (px, py)) if flip else \
                        (distance, (px, py), (qx, qy))
    return best


def separation(pose_a, pose_b, vehicle):
    """
    Return (clearance [m], (nx, ny)) of body A at ``pose_a`` from body B at ``pose_b``.

    Poses are (x, y, yaw) of the reference points; both bodies are ``vehicle``'s
    rectangle. The clearance is `clearance`'s: the distance between the bodies when
    apart, minus the penetration depth when they overlap. (nx, ny) is the unit vector in
    which a translation of A raises it fastest: from B's nearest point to A's when apart,
    along the shortest way out when they overlap or touch.
    """
    first, second = _corners_xy(*pose_a, vehicle), _corners_xy(*pose_b, vehicle)
    depth, axis = math.inf, (1.0, 0.0)
    for polygon in (first, second):
        for k in (0, 1):  # a rectangle's two edge directions
            (ax, ay), (bx, by) = polygon[k], polygon[k + 1]
            norm = math.hypot(bx - ax, by - ay)
            if norm == 0.0:
                continue  # a body of no length or width gives no axis
            nx, ny = -(by - ay) / norm, (bx - ax) / norm
            pa = [px * nx + py * ny for px, py in first]
            pb = [px * nx + py * ny for px, py in second]
            # how far A must move along +n, or along -n, to clear B on this axis
            forward, backward = max(pb) - min(pa), max(pa) - min(pb)
            if min(forward, backward) < depth:
                depth = min(forward, backward)
                axis = (nx, ny) if forward <= backward else (-nx, -ny)
    if depth > 0.0:
        return -depth, axis
    distance, (ax, ay), (bx, by) = _closest_points(first, second)
    if distance == 0.0:  # touching: the separating axis is the way out
        return 0.0, axis
    return distance, ((ax - bx) / distance, (ay - by) / distance)
