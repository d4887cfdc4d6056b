"""
Visualization markers of the formation, for Foxglove or RViz (visualization_msgs).

Pure functions from plain numbers to messages (built with ``types``, as in
`cfc_common.messages`): vehicles as oriented boxes, springs as lines coloured by strain,
the path as a line strip. Strain is the free-length error over
the desired length; its colour saturates at `STRAIN_FULL_SCALE`.
"""

import math

from .conversions import yaw_to_quaternion
from .messages import ROS, time_message
from .topics import WORLD_FRAME

STRAIN_FULL_SCALE = 0.2


def strain_color(strain, types=ROS):
    """
    Return the colour of a spring at ``strain`` = (DL - |L|) / DL.

    Green at rest; toward red as it stretches (strain < 0), toward blue as it compresses.
    """
    level = min(abs(strain) / STRAIN_FULL_SCALE, 1.0)
    if strain < 0.0:
        return types.ColorRGBA(r=level, g=1.0 - level, b=0.0, a=1.0)
    return types.ColorRGBA(r=0.0, g=1.0 - level, b=level, a=1.0)


def _marker(stamp, namespace, marker_id, marker_type, types):
    marker = types.Marker()
    marker.header.stamp = stamp
    marker.header.frame_id = WORLD_FRAME
    marker.ns = namespace
    marker.id = marker_id
    marker.type = marker_type
    marker.action = types.Marker.ADD
    marker.pose.orientation.w = 1.0
    return marker


def vehicle_marker(stamp, marker_id, name, x, y, yaw, vehicle, is_leader, types=ROS):
    """
    Return a CUBE marker for a vehicle: its body (`cfc_core.body`), rear axle at (x, y).

    ``vehicle`` (`VehicleParameters`) gives the body: centred half a wheelbase ahead of
    the rear axle, wheelbase + 2 overhang long, body_width wide.
    """
    marker = _marker(stamp, 'vehicles', marker_id, types.Marker.CUBE, types)
    length = vehicle.wheelbase + 2.0 * vehicle.body_overhang
    width = vehicle.body_width
    marker.pose.position.x = x + 0.5 * vehicle.wheelbase * math.cos(yaw)
    marker.pose.position.y = y + 0.5 * vehicle.wheelbase * math.sin(yaw)
    marker.pose.position.z = 0.25
    q = yaw_to_quaternion(yaw)
    o = marker.pose.orientation
    o.x, o.y, o.z, o.w = q
    marker.scale.x, marker.scale.y, marker.scale.z = length, max(width, 0.1), 0.5
    marker.color = (types.ColorRGBA(r=0.9, g=0.2, b=0.6, a=1.0) if is_leader
                    else types.ColorRGBA(r=0.95, g=0.8, b=0.1, a=1.0))
    marker.text = name
    return marker


def springs_marker(stamp, segments, types=ROS):
    """
    Return one LINE_LIST marker of every spring.

    ``segments`` is a list of ((x_a, y_a), (x_b, y_b), strain).
    """
    marker = _marker(stamp, 'springs', 0, types.Marker.LINE_LIST, types)
    marker.scale.x = 0.08
    for (xa, ya), (xb, yb), strain in segments:
        color = strain_color(strain, types)
        marker.points.extend([types.Point(x=float(xa), y=float(ya), z=0.3),
                              types.Point(x=float(xb), y=float(yb), z=0.3)])
        marker.colors.extend([color, color])
    return marker


# The last path's points as Point messages: (its points, types, [Point]). The monitor sends
# the same path (the same list) once a second: its thousand Points are made once.
_last_path = (None, None, [])


def path_marker(stamp, points, types=ROS):
    """Return a LINE_STRIP marker of the path through ``points`` [(x, y), ...]."""
    global _last_path
    marker = _marker(stamp, 'path', 0, types.Marker.LINE_STRIP, types)
    marker.scale.x = 0.05
    marker.color = types.ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)
    last_points, last_types, made = _last_path
    if points is not last_points or types is not last_types:
        made = [types.Point(x=float(x), y=float(y), z=0.0) for x, y in points]
        _last_path = (points, types, made)
    marker.points = list(made)  # the same Points (never changed), a list of its own
    return marker


def obstacle_marker(stamp, marker_id, obstacle, types=ROS):
    """Return a CYLINDER marker of a `cfc_core.obstacles.Obstacle` disc, 1 m high."""
    marker = _marker(stamp, 'obstacles', marker_id, types.Marker.CYLINDER, types)
    marker.pose.position.x = float(obstacle.x)
    marker.pose.position.y = float(obstacle.y)
    marker.pose.position.z = 0.5
    diameter = 2.0 * float(obstacle.radius)
    marker.scale.x, marker.scale.y, marker.scale.z = diameter, diameter, 1.0
    marker.color = types.ColorRGBA(r=0.45, g=0.45, b=0.5, a=0.9)
    return marker


def formation_markers(step, formation, vehicle, types=ROS, obstacles=()):
    """
    Return the visualization_msgs/MarkerArray of a `MonitorStep` that carries markers.

    Every vehicle's body, every spring coloured by strain (the edges in force at the
    instant), and the path and the ``obstacles`` when the frame carries the path (once a
    second). ``vehicle`` gives the body's size (`VehicleParameters`).
    """
    stamp = time_message(step.t_ns, types)
    frame = step.markers
    markers = types.MarkerArray()
    for index, name in enumerate(formation.vehicles):
        x, y = frame.positions[name]
        markers.markers.append(vehicle_marker(
            stamp, index, name, float(x), float(y), float(frame.headings[name]),
            vehicle, name == formation.leader, types))
    markers.markers.append(springs_marker(stamp, [
        (frame.positions[e.a], frame.positions[e.b], e.free_length_error / e.desired_length)
        for e in step.energy.edges], types))
    if frame.path_points:
        markers.markers.append(path_marker(stamp, frame.path_points, types))
        markers.markers.extend(obstacle_marker(stamp, index, obstacle, types)
                               for index, obstacle in enumerate(obstacles))
    return markers
