"""
The messages of cfc, built from the cores' outputs.

One builder per message, used by the nodes and by the direct engine alike, so both
publish the very same fields. A builder makes the message with its defaults and sets
the fields that carry something. Every builder takes ``types``, the namespace of
message classes it builds with: `ROS` (rclpy's classes, the default) or `PLAIN`, plain
classes of the same shape (`cfc_common.cdr.plain_types`) that `serialized` turns into
the bytes rclpy would send, without rclpy's per-message cost: what the nodes publish at
100 Hz (a raw publish) and what the direct engine writes to its bag.

Every builder takes plain values or a core's output (`cfc_core.vehicle_core`,
`cfc_core.leader_core`, `cfc_core.follower_core`, `cfc_core.monitor_core`) and stamps
with the instant it was computed for (integer nanoseconds of the run's clock).
"""

from builtin_interfaces.msg import Time
from cfc_msgs.msg import (EdgeForce, EdgeState, FormationChange, FormationEnergy,
                          FormationForce, LeaderProgress, Obstacle, ObstacleArray,
                          ObstacleForce, StepAck, VehicleCommand, VehicleForce,
                          VehicleState)
from geometry_msgs.msg import Point, PoseStamped, TransformStamped, Vector3
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from .cdr import encoder, plain_types
from .conversions import yaw_to_quaternion
from .topics import body_frame, odom_frame, WORLD_FRAME

# Spacing of the poses of the published path [m].
PATH_SPACING = 0.25
# Every message class a builder of cfc_common uses.
MESSAGE_CLASSES = (Clock, ColorRGBA, EdgeForce, EdgeState, FormationChange, FormationEnergy,
                   FormationForce, LeaderProgress, Marker, MarkerArray, Obstacle,
                   ObstacleArray, ObstacleForce, Odometry, Path, Point, PoseStamped,
                   StepAck, TFMessage, Time, TransformStamped, Vector3, VehicleCommand,
                   VehicleForce, VehicleState)


class ROS:
    """The rclpy message classes, by name: what the builders build by default."""


for _cls in MESSAGE_CLASSES:
    setattr(ROS, _cls.__name__, _cls)

# The plain classes of the same shape, for `serialized`.
PLAIN = plain_types(*MESSAGE_CLASSES)


_ENCODERS = {}  # message class (plain or rclpy's) -> its `cdr.encoder`


def serialized(message):
    """Return the CDR bytes of a message built on `PLAIN` (or rclpy's), as rclpy writes them."""
    encode = _ENCODERS.get(type(message))
    if encode is None:
        cls = type(message)
        encode = _ENCODERS[cls] = encoder(getattr(cls, 'ros_class', cls))
    return encode(message)


def step_ack(t_ns, node, types=ROS):
    """Return the cfc_msgs/StepAck of ``node`` (its fully qualified name) for step ``t_ns``."""
    return types.StepAck(stamp=time_message(t_ns, types), node=node)


def time_message(t_ns, types=ROS):
    """Return builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return types.Time(sec=sec, nanosec=nanosec)


def clock_message(t_ns, types=ROS):
    """Return the rosgraph_msgs/Clock of integer nanoseconds."""
    return types.Clock(clock=time_message(t_ns, types))


def _set_pose(pose, x, y, yaw):
    pose.position.x, pose.position.y = x, y
    o = pose.orientation
    o.x, o.y, o.z, o.w = yaw_to_quaternion(yaw)


def odometry_message(sample, vehicle, origin, types=ROS):
    """
    Return the nav_msgs/Odometry of a `VehicleSample` of ``vehicle``.

    Pose in the vehicle's odom frame ``<vehicle>/odom``, whose origin in map is
    ``origin`` (a `cfc_core.frames.Frame`: its start); twist in the body frame
    ``<vehicle>/base_link`` (REP-105): forward speed and yaw rate.
    """
    message = types.Odometry()
    message.header.stamp = time_message(sample.t_ns, types)
    message.header.frame_id = odom_frame(vehicle)
    message.child_frame_id = body_frame(vehicle)
    _set_pose(message.pose.pose, *origin.from_parent(sample.x, sample.y, sample.yaw))
    message.twist.twist.linear.x = sample.speed
    message.twist.twist.angular.z = sample.yaw_rate
    return message


def _transform(t_ns, parent, child, x, y, yaw, types):
    transform = types.TransformStamped()
    transform.header.stamp = time_message(t_ns, types)
    transform.header.frame_id = parent
    transform.child_frame_id = child
    transform.transform.translation.x = x
    transform.transform.translation.y = y
    rotation = transform.transform.rotation
    rotation.x, rotation.y, rotation.z, rotation.w = yaw_to_quaternion(yaw)
    return transform


def transform_message(sample, vehicle, origin, types=ROS):
    """
    Return the tf2_msgs/TFMessage of a `VehicleSample`: ``<v>/odom`` -> ``<v>/base_link``.

    REP-105: the body frame's origin at the rear axle's centre, x forward, as the
    odometry's pose (in the odom frame whose origin in map is ``origin``).
    """
    return types.TFMessage(transforms=[_transform(
        sample.t_ns, odom_frame(vehicle), body_frame(vehicle),
        *origin.from_parent(sample.x, sample.y, sample.yaw), types)])


def static_transform_message(vehicle, start, t_ns=0, types=ROS):
    """
    Return the tf2_msgs/TFMessage of map -> ``<vehicle>/odom`` for /tf_static.

    The odom frame's origin is the vehicle's ``start`` pose (x, y, yaw), whose reading
    is `cfc_core.frames.start_frame`.
    """
    return types.TFMessage(transforms=[_transform(
        t_ns, WORLD_FRAME, odom_frame(vehicle), *start, types)])


def vehicle_state_message(sample, vehicle, types=ROS):
    """Return the cfc_msgs/VehicleState of a `VehicleSample` of ``vehicle``."""
    message = types.VehicleState(
        speed=sample.speed, steering_angle=sample.steering_angle,
        steering_rate=sample.steering_rate,
        commanded_throttle_force=sample.commanded_throttle_force,
        throttle_force=sample.throttle_force, friction_force=sample.friction_force,
        generalized_mass=sample.generalized_mass,
        command_timed_out=sample.command_timed_out,
        dropped_commands=sample.dropped_commands)
    message.header.stamp = time_message(sample.t_ns, types)
    message.header.frame_id = body_frame(vehicle)
    return message


def command_message(t_ns, throttle_force, steering_angle, types=ROS):
    """Return a cfc_msgs/VehicleCommand [N, rad] stamped with the state it answers."""
    message = types.VehicleCommand(throttle_force=float(throttle_force),
                                   steering_angle=float(steering_angle))
    message.header.stamp = time_message(t_ns, types)
    return message


def _vector(array, types=ROS):
    return types.Vector3(x=float(array[0]), y=float(array[1]), z=0.0)


def formation_force_message(follower, step, types=ROS):
    """Return the cfc_msgs/FormationForce of a following `FollowerStep` of ``follower``."""
    forces = step.forces
    message = types.FormationForce(
        vehicle=follower,
        edges=[types.EdgeForce(neighbour=edge.neighbour,
                               linear_spring=_vector(edge.linear_spring, types),
                               torsional_spring=_vector(edge.torsional_spring, types),
                               damper=_vector(edge.damper, types)) for edge in forces.edges],
        obstacles=[types.ObstacleForce(obstacle=entry.index, clearance=float(entry.clearance),
                                       force=_vector(entry.force, types))
                   for entry in forces.obstacles],
        vehicles=[types.VehicleForce(vehicle=entry.vehicle, clearance=float(entry.clearance),
                                     force=_vector(entry.force, types))
                  for entry in forces.vehicles],
        resultant=_vector(forces.resultant, types), desired_speed=step.desired_speed,
        desired_heading=step.desired_heading, dropped_poses=step.dropped_poses)
    message.header.stamp = time_message(step.t_ns, types)
    message.header.frame_id = WORLD_FRAME
    return message


def progress_message(step, frame_id, types=ROS):
    """Return the cfc_msgs/LeaderProgress of a `LeaderStep` (path frame ``frame_id``)."""
    message = types.LeaderProgress(
        arc_length=step.arc_length, path_length=step.path_length, fraction=step.fraction,
        cross_track_error=step.cross_track_error, done=step.done, paced=step.paced,
        yielding_to=step.blocked_by)
    message.header.stamp = time_message(step.t_ns, types)
    message.header.frame_id = frame_id
    return message


def path_message(path, t_ns, spacing=PATH_SPACING, types=ROS):
    """Return the nav_msgs/Path of a `cfc_core.path.Path`, a pose every ``spacing`` m."""
    message = types.Path()
    message.header.frame_id = path.frame_id
    message.header.stamp = time_message(t_ns, types)
    _, xs, ys, headings, _ = path.sample_uniform(spacing)
    for x, y, heading in zip(xs, ys, headings):
        pose = types.PoseStamped()
        pose.header.frame_id = path.frame_id
        _set_pose(pose.pose, float(x), float(y), float(heading))
        message.poses.append(pose)
    return message


def path_points(message):
    """Return the [(x, y), ...] of a nav_msgs/Path."""
    return [(p.pose.position.x, p.pose.position.y) for p in message.poses]


def energy_message(step, types=ROS):
    """Return the cfc_msgs/FormationEnergy of a `MonitorStep`."""
    energy = step.energy
    message = types.FormationEnergy(
        potential_energy=float(energy.potential_energy),
        torsional_energy=float(energy.torsional_energy),
        obstacle_energy=float(energy.obstacle_energy),
        vehicle_energy=float(energy.vehicle_energy),
        edges=[types.EdgeState(vehicle_a=e.a, vehicle_b=e.b, length=float(e.length),
                               desired_length=float(e.desired_length),
                               free_length_error=float(e.free_length_error),
                               potential_energy=float(e.potential_energy))
               for e in energy.edges],
        dropped_poses=step.dropped_poses)
    message.header.stamp = time_message(step.t_ns, types)
    message.header.frame_id = WORLD_FRAME
    return message


def obstacles_message(obstacles, t_ns=0, types=ROS):
    """Return the cfc_msgs/ObstacleArray of `cfc_core.obstacles.Obstacle` discs, map frame."""
    message = types.ObstacleArray(obstacles=[
        types.Obstacle(center=types.Point(x=float(o.x), y=float(o.y), z=0.0),
                       radius=float(o.radius)) for o in obstacles])
    message.header.stamp = time_message(t_ns, types)
    message.header.frame_id = WORLD_FRAME
    return message


def change_message(change, document, sequence, types=ROS):
    """
    Return the cfc_msgs/FormationChange of an accepted `FormationChange`.

    ``document`` is the target formation's YAML text; ``sequence`` counts the changes.
    """
    message = types.FormationChange(formation=change.target.name, document=document,
                                    transition_time=float(change.duration),
                                    sequence=int(sequence))
    message.header.stamp = time_message(int(round(change.start * 1e9)), types)
    return message
