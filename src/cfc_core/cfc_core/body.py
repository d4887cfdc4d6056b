"""
The vehicles' bodies as rectangles, and the clearance between two of them.

A body is the rectangle of `VehicleParameters`: along the heading from ``body_overhang``
behind the rear axle (the reference point) to ``body_overhang`` ahead of the front axle
(``wheelbase`` ahead of it), across ``body_width`` centred on the heading. The clearance
between two bodies is the distance between the rectangles when they are apart, and minus
their penetration depth when they overlap (the shortest translation that separates them),
so it is continuous and reaches 0 exactly where they touch.

Everything works on arrays of instants at once (numpy), for the analysis of whole runs.
"""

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
    test on the four edge normals): minus the smallest overlap of their projections on
    those normals, the penetration depth. The test needs rectangles of positive width:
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
            along = np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1))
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
