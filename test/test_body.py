"""The vehicles' bodies (cfc_core.body): their corners and the clearance between two."""

import math

from cfc_core.body import body_corners, clearance, separation
from cfc_core.parameters import VehicleParameters
import numpy as np
import pytest

# Wheelbase 1 m, width 0.6 m, overhang 0.1 m: the body runs from x = -0.1 to 1.1.
VEHICLE = VehicleParameters(wheelbase=1.0, body_width=0.6, body_overhang=0.1)


def test_corners_span_the_overhangs_and_the_width():
    corners = body_corners(0.0, 0.0, 0.0, VEHICLE)
    np.testing.assert_allclose(corners, [[-0.1, -0.3], [1.1, -0.3], [1.1, 0.3], [-0.1, 0.3]])
    turned = body_corners(2.0, 1.0, math.pi / 2, VEHICLE)
    np.testing.assert_allclose(turned, [[2.3, 0.9], [2.3, 2.1], [1.7, 2.1], [1.7, 0.9]],
                               atol=1e-12)


def test_corners_of_many_poses_at_once():
    x = np.array([0.0, 1.0, 2.0])
    corners = body_corners(x, np.zeros(3), np.zeros(3), VEHICLE)
    assert corners.shape == (3, 4, 2)
    np.testing.assert_allclose(corners[:, 0, 0], x - 0.1)


@pytest.mark.parametrize('dx, dy, expected', [
    (5.0, 0.0, 5.0 - 1.2),    # in line: front of the one behind to the back of the other
    (0.0, 2.0, 2.0 - 0.6),    # side by side
    (3.0, 3.0, math.hypot(3.0 - 1.2, 3.0 - 0.6)),  # diagonal: corner to corner
    (1.2, 0.0, 0.0),          # in line, just touching
    (1.1, 0.0, -0.1),         # in line, overlapping by 0.1 m
    (0.0, 0.5, -0.1),         # side by side, overlapping by 0.1 m
    (0.0, 0.0, -0.6),         # on top of each other: the shorter way out is sideways
])
def test_clearance_of_parallel_bodies(dx, dy, expected):
    a = body_corners(0.0, 0.0, 0.0, VEHICLE)
    b = body_corners(dx, dy, 0.0, VEHICLE)
    assert float(clearance(a, b)) == pytest.approx(expected, abs=1e-12)
    assert float(clearance(b, a)) == pytest.approx(expected, abs=1e-12)


def test_clearance_of_crossing_bodies_counts_a_corner_against_an_edge():
    # b turned 90 deg, its rear right corner 0.25 m ahead of a's front edge.
    a = body_corners(0.0, 0.0, 0.0, VEHICLE)
    b = body_corners(1.1 + 0.25 + 0.3, 0.1 + 0.1, math.pi / 2, VEHICLE)
    assert float(clearance(a, b)) == pytest.approx(0.25, abs=1e-12)


def test_reference_points_apart_while_bodies_touch():
    # The case: rear-axle centres 1.1 m apart in line, bodies overlapping.
    a = body_corners(0.0, 0.0, 0.0, VEHICLE)
    b = body_corners(1.1, 0.0, 0.0, VEHICLE)
    assert float(clearance(a, b)) == pytest.approx(1.1 - 1.2, abs=1e-12)  # 1.2 m bodies


def point_to_segment(p, a, b):
    """Return the distance from point p to the segment a-b."""
    along = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + along * (b - a))))


def polygon_distance(p, q):
    """
    Return the distance between two disjoint convex polygons, apart from cfc_core.body.

    It is reached at a vertex of one and an edge of the other: the least of those.
    """
    return min(point_to_segment(vertex, edge[0], edge[1])
               for one, other in ((p, q), (q, p)) for vertex in one
               for edge in zip(other, np.roll(other, -1, axis=0)))


def test_clearance_is_continuous_through_contact():
    a = body_corners(0.0, 0.0, 0.0, VEHICLE)
    dx = np.linspace(1.0, 1.4, 401)
    b = body_corners(dx, np.zeros_like(dx), np.full_like(dx, 0.3), VEHICLE)
    gaps = clearance(np.broadcast_to(a, b.shape), b)
    assert np.all(np.diff(gaps) > 0.0)  # moving away: the clearance only grows
    assert np.max(np.abs(np.diff(gaps))) < 0.01  # no jump at contact
    assert gaps[0] < 0.0 < gaps[-1]
    # Apart, the clearance is the bodies' distance, vertex to edge.
    apart = [k for k in range(dx.size) if gaps[k] > 0.0]
    assert len(apart) > 100
    for k in apart:
        assert gaps[k] == pytest.approx(polygon_distance(a, b[k]), abs=1e-12)
    # b turned by 0.3 rad: its rear left corner, 0.184 m behind its reference point and
    # 0.257 m left, meets a's front edge (x = 1.1) first, at dx = 1.284 m.
    corner_x = -0.1 * math.cos(0.3) - 0.3 * math.sin(0.3)
    assert 0.3 * math.cos(0.3) - 0.1 * math.sin(0.3) < 0.3  # on a's side, within its width
    contact = 1.1 - corner_x
    assert contact == pytest.approx(1.284, abs=1e-3)
    assert np.interp(0.0, gaps, dx) == pytest.approx(contact, abs=1e-4)


# --- separation: one pair on floats, with its direction ---------------------------------

@pytest.mark.parametrize('dx, dy, yaw, expected, direction', [
    (5.0, 0.0, 0.0, 3.8, (-1.0, 0.0)),   # B ahead in line: A backs away
    (0.0, 2.0, 0.0, 1.4, (0.0, -1.0)),   # B on the left: A moves right
    (1.1, 0.0, 0.0, -0.1, (-1.0, 0.0)),  # overlapping in line by 0.1 m
    (0.0, -0.5, 0.0, -0.1, (0.0, 1.0)),  # overlapping side by side by 0.1 m
    (1.2, 0.0, 0.0, 0.0, (-1.0, 0.0)),   # touching: the way out
    # B turned 90 deg, its rear right corner 0.25 m ahead of A's front edge
    (1.1 + 0.25 + 0.3, 0.2, math.pi / 2, 0.25, (-1.0, 0.0)),
])
def test_separation_of_known_poses(dx, dy, yaw, expected, direction):
    gap, (nx, ny) = separation((0.0, 0.0, 0.0), (dx, dy, yaw), VEHICLE)
    assert gap == pytest.approx(expected, abs=1e-12)
    assert (nx, ny) == pytest.approx(direction, abs=1e-12)


def test_separation_is_the_arrays_clearance_and_its_direction_is_the_gradient():
    """Random poses, apart and overlapping: the same clearance; (nx, ny) = grad_A clearance."""
    rng = np.random.default_rng(7)
    h = 1e-6
    overlapping = 0
    for _ in range(400):
        a = (*rng.uniform(-1.0, 1.0, 2), rng.uniform(-math.pi, math.pi))
        b = (*rng.uniform(-2.5, 2.5, 2), rng.uniform(-math.pi, math.pi))
        gap, (nx, ny) = separation(a, b, VEHICLE)
        expected = float(clearance(body_corners(*a, VEHICLE), body_corners(*b, VEHICLE)))
        assert gap == pytest.approx(expected, abs=1e-12), (a, b)
        assert math.hypot(nx, ny) == pytest.approx(1.0, abs=1e-12)
        overlapping += gap < 0.0
        # The clearance's gradient with respect to translating A, by central differences
        # on the arrays' clearance (an independent computation).
        corners_b = body_corners(*b, VEHICLE)
        gradient = [(float(clearance(body_corners(a[0] + ex * h, a[1] + ey * h, a[2], VEHICLE),
                                     corners_b))
                     - float(clearance(body_corners(a[0] - ex * h, a[1] - ey * h, a[2],
                                                    VEHICLE), corners_b))) / (2.0 * h)
                    for ex, ey in ((1.0, 0.0), (0.0, 1.0))]
        assert gradient == pytest.approx([nx, ny], abs=1e-5), (a, b)
    assert 50 < overlapping < 350  # both branches well exercised


def test_separation_is_antisymmetric_in_direction_when_apart():
    a, b = (0.0, 0.0, 0.3), (2.0, 1.5, -1.0)
    gap_ab, n_ab = separation(a, b, VEHICLE)
    gap_ba, n_ba = separation(b, a, VEHICLE)
    assert gap_ab == pytest.approx(gap_ba, abs=1e-12) and gap_ab > 0.0
    assert n_ab == pytest.approx((-n_ba[0], -n_ba[1]), abs=1e-12)


def test_separation_within_a_range_is_exact_inside_it_and_a_bound_beyond_it():
    """
    Pairs nearer than ``within`` get the exact clearance and direction.

    The rest get a separating axis's gap: never more than the clearance, never less than
    ``within``.
    """
    rng = np.random.default_rng(11)
    skipped = 0
    for _ in range(600):
        a = (*rng.uniform(-2.0, 2.0, 2), rng.uniform(-math.pi, math.pi))
        b = (*rng.uniform(-6.0, 6.0, 2), rng.uniform(-math.pi, math.pi))
        within = rng.uniform(0.0, 3.0)
        exact = separation(a, b, VEHICLE)
        gap, (nx, ny) = separation(a, b, VEHICLE, within)
        if exact[0] < within:
            assert (gap, (nx, ny)) == exact, (a, b, within)
        else:
            assert within <= gap <= exact[0] + 1e-12, (a, b, within)
            assert math.hypot(nx, ny) == pytest.approx(1.0, abs=1e-12)
            # the gap between the two bodies' corners projected on (nx, ny), A beyond B
            along_a = body_corners(*a, VEHICLE) @ np.array([nx, ny])
            along_b = body_corners(*b, VEHICLE) @ np.array([nx, ny])
            assert gap == pytest.approx(along_a.min() - along_b.max(), abs=1e-12)
            skipped += gap < exact[0] - 1e-9
    assert skipped > 20  # the bound is used, not only the exact clearance
