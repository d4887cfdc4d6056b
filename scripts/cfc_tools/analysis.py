"""
Time series and metrics of a recorded run, read from its bag alone.

Everything here needs only the bag (any rosbag2 MCAP bag of a cfc run): the vehicles are
the namespaces that publish ``pose``, the formation's edges come from
``/formation/energy``, the leader is the namespace that publishes ``progress``. Messages
are decoded with ``rosbags`` from the schemas stored in the bag, so no ROS installation
is needed to analyse one.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path

from cfc_vehicle_sim.conversions import quaternion_to_yaw, stamp_to_seconds
import numpy as np
from rosbags.highlevel import AnyReader

ENERGY_TOPIC = '/formation/energy'


@dataclass
class RunData:
    """Decoded time series of a run; times [s] on the simulation's clock."""

    poses: dict = field(default_factory=dict)  # name -> (N, 4) t, x, y, yaw
    energy_t: np.ndarray = None
    potential_energy: np.ndarray = None
    torsional_energy: np.ndarray = None
    edge_names: list = field(default_factory=list)  # 'a-b'
    free_length_errors: np.ndarray = None  # (N, edges)
    leader: str = None
    progress: np.ndarray = None  # (N, 5) t, arc_length, fraction, cross_track, done
    path: np.ndarray = None  # (N, 2) the leader's path
    start_time: float = 0.0  # the first leader progress stamp (the leader's start)
    counts: dict = field(default_factory=dict)  # topic -> messages in the bag

    @property
    def vehicles(self):
        return list(self.poses)


def read_run(bag_folder):
    """Decode the poses, energy, progress and path of the bag in ``bag_folder``."""
    data = RunData()
    poses, energy, progress = {}, [], []
    with AnyReader([Path(bag_folder)]) as reader:
        data.counts = {c.topic: c.msgcount for c in reader.connections}
        wanted = []
        for connection in reader.connections:
            parts = connection.topic.strip('/').split('/')
            if connection.topic == ENERGY_TOPIC or (len(parts) == 2 and (
                    (parts[1] == 'pose' and connection.msgtype == 'geometry_msgs/msg/PoseStamped')
                    or (parts[1] == 'progress'
                        and connection.msgtype == 'cfc_msgs/msg/LeaderProgress')
                    or (parts[1] == 'path' and connection.msgtype == 'nav_msgs/msg/Path'))):
                wanted.append(connection)
        for connection, _, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            parts = connection.topic.strip('/').split('/')
            t = stamp_to_seconds(message.header.stamp)  # every wanted type has a header
            if connection.topic == ENERGY_TOPIC:
                if not data.edge_names:
                    data.edge_names = [f'{e.vehicle_a}-{e.vehicle_b}' for e in message.edges]
                energy.append([t, message.potential_energy,
                               message.torsional_energy,
                               *[e.free_length_error for e in message.edges]])
            elif parts[1] == 'pose':
                p = message.pose
                q = p.orientation
                poses.setdefault(parts[0], []).append(
                    [t, p.position.x, p.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
            elif parts[1] == 'progress':
                data.leader = parts[0]
                progress.append([t, message.arc_length, message.fraction,
                                 message.cross_track_error, float(message.done)])
            else:
                data.path = np.array([[q.pose.position.x, q.pose.position.y]
                                      for q in message.poses])
    for name in sorted(poses, key=lambda n: (n != data.leader, n)):
        data.poses[name] = np.array(sorted(poses[name]))
    if energy:
        energy = np.array(sorted(energy))
        data.energy_t = energy[:, 0]
        data.potential_energy = energy[:, 1]
        data.torsional_energy = energy[:, 2]
        data.free_length_errors = energy[:, 3:]
    if progress:
        data.progress = np.array(sorted(progress))
        data.start_time = _moving_start(data)
    elif data.poses:
        data.start_time = min(series[0, 0] for series in data.poses.values())
    return data


def _moving_start(data):
    """Return the time the leader started to move [s] (the progress began to grow)."""
    arc = data.progress[:, 1]
    moving = np.nonzero(arc > arc[0] + 1e-3)[0]
    return float(data.progress[moving[0] - 1 if moving.size and moving[0] > 0 else 0, 0])


def _interpolate(series, times):
    return np.column_stack([np.interp(times, series[:, 0], series[:, k]) for k in (1, 2)])


def min_separation(data):
    """Return (distance [m], name_a, name_b): the closest two vehicles came."""
    names = data.vehicles
    if len(names) < 2:
        return math.inf, None, None
    start = max(series[0, 0] for series in data.poses.values())
    end = min(series[-1, 0] for series in data.poses.values())
    times = np.arange(start, end, 0.01) if end > start else np.array([start])
    positions = {name: _interpolate(data.poses[name], times) for name in names}
    best = (math.inf, None, None)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            distance = float(np.min(np.hypot(*(positions[a] - positions[b]).T)))
            best = min(best, (distance, a, b), key=lambda item: item[0])
    return best


def compute_metrics(data, settle_time=30.0):
    """
    Return the metrics of a run as a plain dict (for ``metrics.json``).

    "After settling" is from ``settle_time`` seconds after the leader's start to the end.
    """
    metrics = {'vehicles': data.vehicles, 'leader': data.leader,
               'settle_time': settle_time, 'messages_per_topic': data.counts}
    end = max((series[-1, 0] for series in data.poses.values()), default=data.start_time)
    metrics['duration'] = float(end - data.start_time)
    if data.progress is not None:
        done = np.nonzero(data.progress[:, 4] > 0.5)[0]
        metrics['leader_done'] = bool(done.size)
        metrics['leader_done_time'] = (float(data.progress[done[0], 0] - data.start_time)
                                       if done.size else None)
        moving = data.progress[data.progress[:, 0] >= data.start_time]
        metrics['leader_cross_track_rms'] = float(np.sqrt(np.mean(moving[:, 3] ** 2)))
        metrics['leader_cross_track_max'] = float(np.max(np.abs(moving[:, 3])))
        metrics['leader_final_fraction'] = float(data.progress[-1, 2])
    if data.potential_energy is not None:
        t = data.energy_t - data.start_time
        settled = t >= settle_time
        pe = data.potential_energy
        metrics['potential_energy_peak'] = float(np.max(pe))
        metrics['potential_energy_final'] = float(pe[-1])
        metrics['potential_energy_mean_after_settling'] = (
            float(np.mean(pe[settled])) if settled.any() else None)
        errors = data.free_length_errors[settled]
        metrics['free_length_error_rms_after_settling'] = (
            float(np.sqrt(np.mean(errors ** 2))) if errors.size else None)
        metrics['free_length_error_max_after_settling'] = (
            float(np.max(np.abs(errors))) if errors.size else None)
        metrics['torsional_energy_peak'] = float(np.max(data.torsional_energy))
    distance, a, b = min_separation(data)
    metrics['min_separation'] = distance if math.isfinite(distance) else None
    metrics['min_separation_pair'] = [a, b] if a else None
    return metrics
