"""
The messages of cfc, built from the cores' outputs.

One builder per message, used by the nodes and by the direct engine alike, so both
publish the very same fields. Every builder takes ``types``, the namespace of message
classes it builds with: `ROS` (rclpy's classes, the default, what the nodes publish) or
the direct engine's plain classes of the same shape (`cfc_bringup.cdr.plain_types`),
which serialize to the same bytes without rclpy's per-message cost.

Every builder takes plain values or a core's output (`cfc_core.vehicle_core`,
`cfc_core.leader_core`, `cfc_core.follower_core`, `cfc_core.monitor_core`) and stamps
with the instant it was computed for (integer nanoseconds of the run's clock).
"""

from builtin_interfaces.msg import Time
from cfc_msgs.msg import (EdgeForce, EdgeState, FormationEnergy, FormationForce,
                          LeaderProgress, VehicleCommand, VehicleState)
from geometry_msgs.msg import (Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Twist,
                               TwistWithCovariance, Vector3)
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from .conversions import yaw_to_quaternion
from .topics import body_frame, WORLD_FRAME

# Spacing of the poses of the published path [m].
PATH_SPACING = 0.25
# Every message class a builder of cfc_common uses.
MESSAGE_CLASSES = (Clock, ColorRGBA, EdgeForce, EdgeState, FormationEnergy, FormationForce,
                   Header, LeaderProgress, Marker, MarkerArray, Odometry, Path, Point, Pose,
                   PoseStamped, PoseWithCovariance, Quaternion, Time, Twist,
                   TwistWithCovariance, Vector3, VehicleCommand, VehicleState)


class ROS:
    """The rclpy message classes, by name: what the builders build by default."""


for _cls in MESSAGE_CLASSES:
    setattr(ROS, _cls.__name__, _cls)


def time_message(t_ns, types=ROS):
    """Return builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return types.Time(sec=sec, nanosec=nanosec)


def clock_message(t_ns, types=ROS):
    """Return the rosgraph_msgs/Clock of integer nanoseconds."""
    return types.Clock(clock=time_message(t_ns, types))


def _header(t_ns, frame_id, types):
    return types.Header(stamp=time_message(t_ns, types), frame_id=frame_id)


def _pose(x, y, yaw, types):
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return types.Pose(position=types.Point(x=x, y=y, z=0.0),
                      orientation=types.Quaternion(x=qx, y=qy, z=qz, w=qw))


def pose_message(sample, types=ROS):
    """Return the geometry_msgs/PoseStamped (frame map) of a `VehicleSample`."""
    return types.PoseStamped(header=_header(sample.t_ns, WORLD_FRAME, types),
                             pose=_pose(sample.x, sample.y, sample.yaw, types))


def odometry_message(sample, vehicle, types=ROS):
    """
    Return the nav_msgs/Odometry of a `VehicleSample` of ``vehicle``.

    Pose in map; twist in the body frame ``<vehicle>/base_link`` (REP-105): forward
    speed and yaw rate.
    """
    twist = types.Twist(linear=types.Vector3(x=sample.speed, y=0.0, z=0.0),
                        angular=types.Vector3(x=0.0, y=0.0, z=sample.yaw_rate))
    return types.Odometry(
        header=_header(sample.t_ns, WORLD_FRAME, types), child_frame_id=body_frame(vehicle),
        pose=types.PoseWithCovariance(pose=_pose(sample.x, sample.y, sample.yaw, types)),
        twist=types.TwistWithCovariance(twist=twist))


def vehicle_state_message(sample, vehicle, types=ROS):
    """Return the cfc_msgs/VehicleState of a `VehicleSample` of ``vehicle``."""
    message = types.VehicleState(
        speed=sample.speed, steering_angle=sample.steering_angle,
        steering_rate=sample.steering_rate,
        commanded_throttle_force=sample.commanded_throttle_force,
        throttle_force=sample.throttle_force, friction_force=sample.friction_force,
        generalized_mass=sample.generalized_mass,
        command_timed_out=sample.command_timed_out,
        dropped_commands=sample.dropped_commands,
        header=_header(sample.t_ns, body_frame(vehicle), types))
    return message


def command_message(t_ns, throttle_force, steering_angle, types=ROS):
    """Return a cfc_msgs/VehicleCommand [N, rad] stamped with the state it answers."""
    return types.VehicleCommand(header=types.Header(stamp=time_message(t_ns, types)),
                                throttle_force=float(throttle_force),
                                steering_angle=float(steering_angle))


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
        resultant=_vector(forces.resultant, types), desired_speed=step.desired_speed,
        desired_heading=step.desired_heading, dropped_poses=step.dropped_poses,
        header=_header(step.t_ns, WORLD_FRAME, types))
    return message


def progress_message(step, frame_id, types=ROS):
    """Return the cfc_msgs/LeaderProgress of a `LeaderStep` (path frame ``frame_id``)."""
    message = types.LeaderProgress(
        arc_length=step.arc_length, path_length=step.path_length, fraction=step.fraction,
        cross_track_error=step.cross_track_error, done=step.done,
        header=_header(step.t_ns, frame_id, types))
    return message


def path_message(path, t_ns, spacing=PATH_SPACING, types=ROS):
    """Return the nav_msgs/Path of a `cfc_core.path.Path`, a pose every ``spacing`` m."""
    message = types.Path()
    message.header.frame_id = path.frame_id
    message.header.stamp = time_message(t_ns, types)
    _, xs, ys, headings, _ = path.sample_uniform(spacing)
    for x, y, heading in zip(xs, ys, headings):
        message.poses.append(types.PoseStamped(
            header=types.Header(frame_id=path.frame_id),
            pose=_pose(float(x), float(y), float(heading), types)))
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
        edges=[types.EdgeState(vehicle_a=e.a, vehicle_b=e.b, length=float(e.length),
                               desired_length=float(e.desired_length),
                               free_length_error=float(e.free_length_error),
                               potential_energy=float(e.potential_energy))
               for e in energy.edges],
        dropped_poses=step.dropped_poses, header=_header(step.t_ns, WORLD_FRAME, types))
    return message
