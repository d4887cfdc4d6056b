"""
Time series and metrics of a recorded run, read from its bag alone.

Everything here needs only the bag (any rosbag2 MCAP bag of a cfc run): the vehicles are
the namespaces that publish ``odom`` (nav_msgs/Odometry: pose and forward speed; a bag
recorded before the vehicles' one state message, with a ``pose`` topic
(geometry_msgs/PoseStamped) and no ``odom``, is read from its poses). The poses are in
map: each odometry message's pose composed with map -> its frame (``<v>/odom``, from
``/tf_static``: REP-105, `cfc_core.frames`); odometry recorded in ``map`` (bags of the
layout before the odom frames) is taken as it is. The formation's
edges come from ``/formation/energy``, the leader is the namespace with a ``progress``
topic (cfc_msgs/LeaderProgress, a diagnostic: sent at the diagnostics rate), the
obstacles come from ``/obstacles`` and the formation changes from
``/formation/transition``, the formation constants set live from ``/parameter_events``
(`cfc_analysis.live_constants`). During a change the energy's edges are those of both
formations, and after it those of the new one: an edge's series is NaN where the
formation in force has no such edge. Messages
are decoded with ``rosbags`` from the schemas stored in the bag, so no ROS installation
is needed to analyse one; the odometry, most of a bag, is read from its CDR bytes
(`cfc_common.odometry_wire`, as the nodes read it; ``test/test_odometry_wire.py``
compares it with a decoder's).
"""

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import pickle
import struct

from cfc_bag.bag import bag_messages, BagError, check_bag, Decoder, recover_hint, topic_types
from cfc_common.conversions import (map_transforms_of, obstacles_of, quaternion_to_yaw,
                                    stamp_to_seconds)
from cfc_common.odometry_wire import odometry_rows
from cfc_common.topics import (ENERGY_TOPIC, OBSTACLES_TOPIC, TF_STATIC_TOPIC,
                               TRANSITION_TOPIC, WORLD_FRAME)
from cfc_core.body import body_corners, clearance, reach
from cfc_core.energy import ORIENTATION_HELD
from cfc_core.formation import build_formation, Formation
from cfc_core.frames import Frame
from cfc_core.obstacles import body_clearance, obstacles_document, ObstacleSchedule
from cfc_core.pacing import formation_lags
from cfc_core.parameters import VehicleParameters
import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError
import yaml

from .live_constants import (constant_sets, edge_energy_record_error, MONITOR,
                             PARAMETER_EVENTS_TOPIC)
from .settling import (cruise_window, detrended, first_holding, SETTLING_BAND, SETTLING_HOLD,
                       SHAPE_TOLERANCE)
from .shape import corner_lag, corners, longest, shape_series
from .wire import energy_group, energy_rows, EnergyReader


@dataclass
class RunData:
    """Decoded time series of a run; times [s] on the simulation's clock."""

    poses: dict = field(default_factory=dict)  # name -> (N, 4) t, x, y, yaw
    speeds: dict = field(default_factory=dict)  # name -> (N, 2) t, forward speed (odom)
    energy_t: np.ndarray = None
    energy_log_t: np.ndarray = None  # when the recorder received each energy [s]
    potential_energy: np.ndarray = None
    torsional_energy: np.ndarray = None
    edge_names: list = field(default_factory=list)  # 'a-b', every edge of the run
    desired_lengths: np.ndarray = None  # (edges,) DL of each edge, its last [m]
    free_length_errors: np.ndarray = None  # (N, edges); NaN where the edge is not in force
    edge_energies: np.ndarray = None  # (N, edges) each spring's potential energy [J]
    obstacle_energy: np.ndarray = None  # (N,) the repulsion potential [J]
    vehicle_energy: np.ndarray = None  # (N,) the vehicles' repulsion potential [J]
    obstacles: tuple = ()  # cfc_core.obstacles.Obstacle, every one that was in force
    # (from [s], obstacles): each /obstacles set, in force from its stamp (or, stamped
    # before, from when it was logged: `cfc_core.obstacles.ObstacleSchedule`)
    obstacle_sets: list = field(default_factory=list)
    changes: list = field(default_factory=list)  # (start [s], end [s], formation name)
    leader: str = None
    progress: np.ndarray = None  # (N, 5) t, arc_length, fraction, cross_track, done
    path: np.ndarray = None  # (N, 2) the leader's path
    start_time: float = 0.0  # the leader's start (`_moving_start`)
    final_edges: np.ndarray = None  # (edges,) bool: the edge is in the final formation
    counts: dict = field(default_factory=dict)  # topic -> messages in the bag
    # formation constants set live (`live_constants.ConstantSet`), in the bag's order
    constant_sets: list = field(default_factory=list)

    @property
    def vehicles(self):
        return list(self.poses)


def read_run(bag_folder):
    """
    Decode the states, energy, progress and path of the bag in ``bag_folder``.

    A folder that is not a complete, readable bag raises `bag.BagError` (one line).
    """
    bag = check_bag(bag_folder)
    try:
        return _read_run(bag)
    except _UNREADABLE as error:
        raise BagError(f'{bag_folder}: unreadable ({type(error).__name__}: '
                       f'{" ".join(str(error).split())}); {recover_hint(bag_folder)}') \
            from error


# What decoding raises on a bag whose records are sound but whose messages or
# definitions are not (`bag.bag_messages` says which records are not).
_UNREADABLE = (SerdeError, TypesysError, UnicodeDecodeError, struct.error)


def _wanted(topic, type_name):
    """Whether `read_run` decodes ``topic`` (of ``type_name``)."""
    parts = topic.strip('/').split('/')
    kind = parts[1] if len(parts) == 2 else None
    return topic in (ENERGY_TOPIC, OBSTACLES_TOPIC, TRANSITION_TOPIC, PARAMETER_EVENTS_TOPIC,
                     TF_STATIC_TOPIC) or (kind, type_name) in _READ


def _read_run(bag):
    reader = RunReader(topic_types(bag))
    add = reader.add
    for message in bag_messages(bag, _wanted):
        add(*message)
    return reader.finish(bag.counts, bag.folder)


class RunReader:
    """
    `read_run`'s decoding of a bag's messages, handed over one by one in the bag's order.

    ``types`` maps every topic of the bag to its type name. `add` takes each message
    `_wanted` picks (topic, type name, log time [ns], CDR bytes, its schema's
    definition), `finish` returns the `RunData`. `read_run` hands it a bag's messages;
    `RunTap`, a run's, while its bag is written. The odometry and the energy, most of a
    bag, are read from their bytes (`odometry_wire.odometry_rows`, `wire.energy_rows`)
    ``BLOCK`` messages at a time as they come, so that little is left for `finish`.
    """

    BLOCK = 1024

    def __init__(self, types):
        self.types = types
        self.data = RunData()
        self._raw_odometry = {}  # vehicle -> its serialized odometry not read yet
        self._odometry = {}  # vehicle -> [odometry_rows' (rows, frames)], block by block
        self._old_poses, self._energy, self._progress = {}, [], []
        # the energies not read yet: their places among all the energies, bytes; every
        # energy's log time
        self._raw_places, self._raw_energy, self._energy_log_ns = [], [], []
        self._statics = {}  # frame -> [(log time [s], x, y, yaw)]: each map -> frame
        for topic, type_name in types.items():
            parts = topic.strip('/').split('/')
            if len(parts) == 2 and (parts[1], type_name) == ('progress',
                                                             'cfc_msgs/msg/LeaderProgress'):
                self.data.leader = parts[0]
        self._decode, self._energy_reader = Decoder(), EnergyReader()

    def add(self, topic, type_name, log_time, raw, definition):
        """Take one message of the bag (the next in its order)."""
        data = self.data
        if type_name == ODOMETRY_TYPE and topic.endswith('/odom'):
            # Most of a bag: read from its bytes (`odometry_wire`, what the nodes read).
            name = topic.strip('/').split('/')[0]
            raw_odometry = self._raw_odometry.setdefault(name, [])
            raw_odometry.append(raw)
            if len(raw_odometry) >= self.BLOCK:
                self._read_odometry(name)
            return
        if topic == ENERGY_TOPIC and self._energy_reader.knows(definition):
            # read from its bytes too (`wire.energy_rows`)
            self._raw_places.append(len(self._energy_log_ns))
            self._raw_energy.append(raw)
            self._energy_log_ns.append(log_time)
            if len(self._raw_energy) >= self.BLOCK:
                self._read_energy()
            return
        message = self._decode(type_name, definition, raw)
        if topic == PARAMETER_EVENTS_TOPIC:
            data.constant_sets += constant_sets(message, log_time * 1e-9)
            return
        if topic == TF_STATIC_TOPIC:
            try:
                for frame, x, y, yaw in map_transforms_of(message):
                    self._statics.setdefault(frame, []).append((log_time * 1e-9, x, y, yaw))
            except ValueError:
                pass  # dropped, as the nodes drop it: the transforms held are kept
            return
        parts = topic.strip('/').split('/')
        t = stamp_to_seconds(message.header.stamp)  # every other type has a header
        if topic == ENERGY_TOPIC:
            # (bags of older runs have neither repulsion's energy)
            self._energy.append(energy_group(
                len(self._energy_log_ns), t, message.potential_energy,
                message.torsional_energy, getattr(message, 'obstacle_energy', 0.0),
                getattr(message, 'vehicle_energy', 0.0),
                {f'{e.vehicle_a}-{e.vehicle_b}': (
                    e.free_length_error, e.potential_energy, e.desired_length)
                 for e in message.edges}))
            self._energy_log_ns.append(log_time)
        elif topic == OBSTACLES_TOPIC:
            try:
                data.obstacle_sets.append((max(t, log_time * 1e-9), obstacles_of(message)))
            except ValueError:
                pass  # dropped, as the nodes drop it: the last good obstacles hold
        elif topic == TRANSITION_TOPIC:
            data.changes.append((t, t + message.transition_time, message.formation))
        elif parts[1] == 'pose':
            p = message.pose
            q = p.orientation
            self._old_poses.setdefault(parts[0], []).append(
                [t, p.position.x, p.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
        elif parts[1] == 'progress':
            self._progress.append([t, message.arc_length, message.fraction,
                                   message.cross_track_error, float(message.done),
                                   float(getattr(message, 'paced', False)),
                                   float(getattr(message, 'yielding_to', -1))])
        else:
            data.path = np.array([[q.pose.position.x, q.pose.position.y]
                                  for q in message.poses])

    def _read_odometry(self, name):
        self._odometry.setdefault(name, []).append(odometry_rows(self._raw_odometry[name]))
        self._raw_odometry[name] = []

    def _read_energy(self):
        places = np.array(self._raw_places)
        self._energy += [(places[indices], *rest)
                         for indices, *rest in energy_rows(self._raw_energy)]
        self._raw_places, self._raw_energy = [], []

    def finish(self, counts, folder):
        """
        Return the `RunData` of the messages taken.

        ``counts`` maps topics to their messages in the bag (`bag.Bag.counts`: the
        topics with some); ``folder``, the bag's, names it in a `BagError`.
        """
        data = self.data
        # Every topic the bag lists, those without a message too (the MCAP summaries count
        # only the channels that have some).
        data.counts = {topic: counts.get(topic, 0) for topic in self.types}
        for name, raw_odometry in self._raw_odometry.items():
            if raw_odometry:
                self._read_odometry(name)
        odometry = _in_map(_odometry_by_frame(self._odometry), self._statics, folder)
        old_poses = self._old_poses
        for name in sorted(set(odometry) | set(old_poses), key=lambda n: (n != data.leader, n)):
            if name in odometry:
                series = odometry[name]
                data.poses[name] = series[:, :4]
                data.speeds[name] = series[:, [0, 4]]
            else:
                data.poses[name] = np.array(sorted(old_poses[name]))
        if self._raw_energy:
            self._read_energy()
        energy = self._energy
        if energy:
            edges = _energy_series(data, energy, np.array(self._energy_log_ns) * 1e-9)
            data.free_length_errors = edges[:, :, 0]
            data.edge_energies = edges[:, :, 1]
            # each edge's last desired length (the formation's at the end, for an edge in
            # it)
            last = np.array([np.nonzero(~np.isnan(edges[:, j, 2]))[0][-1]
                             for j in range(len(data.edge_names))], dtype=int)
            data.desired_lengths = edges[last, np.arange(len(data.edge_names)), 2]
            data.final_edges = ~np.isnan(edges[-1, :, 0])
        data.changes.sort()
        # Every obstacle that was ever in force, in the order they came.
        data.obstacles = tuple(dict.fromkeys(
            obstacle for _, obstacles in data.obstacle_sets for obstacle in obstacles))
        if self._progress:
            data.progress = np.array(sorted(self._progress))
        data.start_time = _moving_start(data)
        return data


class RunTap:
    """
    The `RunData` of a bag as it is written: a `cfc_bag.forked_writer` tap.

    It hands each message `_wanted` picks to a `RunReader` as the bag's writer writes it;
    `finish` returns what `read_run` reads of the finished bag (``test/test_run_tap.py``
    compares them field by field).
    """

    def __init__(self, folder):
        self.folder = folder  # the bag's
        self.topics = []  # bag.Topic, in the order registered
        self.wanted = {}  # channel id -> its definition, of the topics read
        self.reader = None

    def topic(self, topic, definition):
        """Take a topic the bag registers (a `bag.Topic`) and its definition's bytes."""
        self.topics.append(topic)
        if _wanted(topic.name, topic.type_name):
            self.wanted[topic.channel_id] = definition

    def batch(self, messages, log_time):
        """Take a batch the bag writes: (`bag.Topic`, CDR bytes), logged at ``log_time``."""
        if self.reader is None:  # every topic is registered before the first message
            self.reader = RunReader({topic.name: topic.type_name for topic in self.topics})
        wanted, add = self.wanted, self.reader.add
        for topic, raw in messages:
            definition = wanted.get(topic.channel_id)
            if definition is not None:
                add(topic.name, topic.type_name, log_time, raw, definition)

    def finish(self):
        """Return the `RunData` of what was written."""
        if self.reader is None:
            self.reader = RunReader({topic.name: topic.type_name for topic in self.topics})
        return self.reader.finish({topic.name: topic.count for topic in self.topics
                                   if topic.count}, self.folder)


def hand_off(handoff, run_folder, data):
    """
    Leave a run's decoded bag in the folder ``handoff``, for `handed_off`.

    A matrix's runs do (`cfc_bringup.run_folder.hand_off`), so that its report does not
    read their bags again. A disk that refuses it leaves nothing: the report reads the bag.
    """
    path = handoff_path(handoff, run_folder)
    try:
        with open(path + '.tmp', 'wb') as handle:
            pickle.dump(data, handle, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(path + '.tmp', path)
    except OSError:
        pass


def handed_off(handoff, run_folder):
    """Return the `RunData` `hand_off` left in ``handoff`` for ``run_folder``, or None."""
    try:  # written by the matrix's own runs, in its own folder
        with open(handoff_path(handoff, run_folder), 'rb') as handle:
            return pickle.load(handle)  # noqa: S301
    except (OSError, EOFError, pickle.UnpicklingError):
        return None


def handoff_path(handoff, run_folder):
    """Return where `hand_off` leaves the data of ``run_folder`` in ``handoff``."""
    return os.path.join(handoff, os.path.basename(os.path.normpath(run_folder)) + '.pickle')


def _energy_series(data, groups, log_t):
    """
    Fill ``data``'s energy series from ``groups``; return the (N, edges, 3) edges.

    ``groups`` are `wire.energy_rows`' groups, their indices the messages' places in the
    bag. The rows are sorted by stamp (the bag's order among equal stamps); an edge not
    in a message is NaN there. The edges are named in the order they first appear (by
    stamp, then within the message).
    """
    places = np.concatenate([group[0] for group in groups])
    t = np.concatenate([group[1] for group in groups])
    energies = np.concatenate([group[2] for group in groups])
    order = np.lexsort((places, t))  # by stamp, then by place in the bag
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    first = {}  # name -> (the first row it is in, its place in that row)
    start = 0
    for indices, _, _, names, _ in groups:
        row = int(rank[start:start + len(indices)].min())
        for column, name in enumerate(names):
            first[name] = min(first.get(name, (row, column)), (row, column))
        start += len(indices)
    data.edge_names = sorted(first, key=first.get)
    data.energy_t = t[order]
    data.energy_log_t = log_t[places[order]]
    data.potential_energy, data.torsional_energy, data.obstacle_energy, \
        data.vehicle_energy = energies[order].T.copy()
    column = {name: j for j, name in enumerate(data.edge_names)}
    edges = np.full((len(order), len(data.edge_names), 3), np.nan)
    start = 0
    for indices, _, _, names, values in groups:
        rows = rank[start:start + len(indices)]
        if names:
            edges[rows[:, None], [column[name] for name in names]] = values
        start += len(indices)
    return edges


def _odometry_by_frame(blocks):
    """
    Return (name, frame) -> (N, 5) t, x, y, yaw, speed, in the bag's order.

    ``blocks`` maps each vehicle to `odometry_rows`' (rows, frames) of its serialized
    odometry, block after block in the bag's order; the frame is the message's, without a
    leading slash.
    """
    odometry = {}
    for name, read in blocks.items():
        rows = np.concatenate([block_rows for block_rows, _ in read])
        parts = {}
        start = 0
        for block_rows, frames in read:
            for frame, indices in frames:
                parts.setdefault(frame.decode().lstrip('/'), []).append(indices + start)
            start += len(block_rows)
        for frame, indices in parts.items():
            odometry[(name, frame)] = rows[np.sort(np.concatenate(indices))]
    return odometry


def _in_map(odometry, statics, folder):
    """
    Return name -> (N, 5) t, x, y, yaw, speed in map, sorted by time, of every vehicle.

    ``odometry`` maps (name, frame) to its rows in that frame; each frame's rows are
    composed with map -> frame (`cfc_core.frames.Frame`), the transform in force when
    they were stamped (the latest logged before; the first for rows before it). A
    vehicle's odometry in a frame the bag gives no transform for cannot be put on the
    map: BagError (one line).
    """
    rows = {}
    for (name, frame), values in odometry.items():
        series = np.array(values, dtype=float)
        if frame != WORLD_FRAME:
            transforms = statics.get(frame)
            if not transforms:
                raise BagError(f'{folder}: the odometry of {name} is in {frame}, and '
                               f'{TF_STATIC_TOPIC} holds no transform map -> {frame}')
            transforms.sort(key=lambda row: row[0])
            which = np.maximum(np.searchsorted([row[0] for row in transforms],
                                               series[:, 0], side='right') - 1, 0)
            for index, (_, x, y, yaw) in enumerate(transforms):
                at = which == index
                if at.any():
                    series[at, 1], series[at, 2], series[at, 3] = Frame(x, y, yaw).to_parent(
                        series[at, 1], series[at, 2], series[at, 3])
        rows.setdefault(name, []).append(series)
    in_map = {}
    for name, parts in rows.items():
        series = np.concatenate(parts)
        in_map[name] = series[np.argsort(series[:, 0], kind='stable')]
    return in_map


ODOMETRY_TYPE = 'nav_msgs/msg/Odometry'
# (topic's last name part, type) of what `read_run` decodes, besides the energy.
_READ = {('odom', ODOMETRY_TYPE), ('pose', 'geometry_msgs/msg/PoseStamped'),
         ('progress', 'cfc_msgs/msg/LeaderProgress'), ('path', 'nav_msgs/msg/Path')}


def _moving_start(data):
    """
    Return the time the leader started to move [s]: the last instant before it did.

    From the leader's measured speed (its odometry, every step) when the bag has it,
    else from its progress (the arc length began to grow), else the first pose.
    """
    speeds = data.speeds.get(data.leader)
    if speeds is not None and len(speeds):
        moving = np.nonzero(speeds[:, 1] > 0.0)[0]
        return float(speeds[moving[0] - 1 if moving.size and moving[0] > 0 else 0, 0])
    if data.progress is not None:
        arc = data.progress[:, 1]
        moving = np.nonzero(arc > arc[0] + 1e-3)[0]
        return float(data.progress[moving[0] - 1 if moving.size and moving[0] > 0 else 0, 0])
    if data.poses:
        return min(series[0, 0] for series in data.poses.values())
    return 0.0


def _interpolate(series, times):
    return np.column_stack([np.interp(times, series[:, 0], series[:, k]) for k in (1, 2)])


def pose_at(series, t):
    """Return (x, y, yaw) of a (N, 4) pose series at time ``t``, the yaw unwrapped."""
    yaw = np.unwrap(series[:, 3])
    return (float(np.interp(t, series[:, 0], series[:, 1])),
            float(np.interp(t, series[:, 0], series[:, 2])),
            float(np.interp(t, series[:, 0], yaw)))


def _grid(data, names, rate=100.0):
    start = max(data.poses[name][0, 0] for name in names)
    end = min(data.poses[name][-1, 0] for name in names)
    return np.arange(start, end, 1.0 / rate) if end > start else np.array([start])


def min_separation(data):
    """Return (distance [m], name_a, name_b): the closest two reference points came."""
    names = data.vehicles
    if len(names) < 2:
        return math.inf, None, None
    times = _grid(data, names)
    positions = {name: _interpolate(data.poses[name], times) for name in names}
    best = (math.inf, None, None)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            distance = float(np.min(np.hypot(*(positions[a] - positions[b]).T)))
            best = min(best, (distance, a, b), key=lambda item: item[0])
    return best


def min_body_clearance(data, vehicle):
    """
    Return (clearance [m], name_a, name_b, t [s since the start]): the bodies' closest.

    The bodies are the rectangles of ``vehicle`` (`cfc_core.body`) at the recorded poses,
    interpolated on a common 100 Hz grid (the heading unwrapped); negative when two
    overlap (minus the depth).
    """
    names = data.vehicles
    if len(names) < 2:
        return math.inf, None, None, None
    times = _grid(data, names)
    corners, points = {}, []
    for name in names:
        series = data.poses[name]
        x, y = _interpolate(series, times).T
        yaw = np.interp(times, series[:, 0], np.unwrap(series[:, 3]))
        corners[name] = body_corners(x, y, yaw, vehicle)
        points.append(x + 1j * y)
    points = np.array(points)
    # No two bodies are nearer than their reference points' distance less twice the
    # reach of a body (each lies in that disc): at no instant whose bound exceeds the
    # least clearance found so far, or the pair's clearance where its bound is least, can
    # the pair hold the least. Only the other instants are measured, in order: the least
    # and its first instant are those of measuring every one.
    far = 2.0 * reach(vehicle) + 1e-9
    best = (math.inf, None, None, None)
    for i, a in enumerate(names):
        bounds = np.abs(points[i + 1:] - points[i]) - far  # (pairs, instants)
        for b, bound in zip(names[i + 1:], bounds):
            if not bound.min() <= best[0]:
                continue
            nearest = int(np.argmin(bound))
            limit = min(float(clearance(corners[a][nearest], corners[b][nearest])), best[0])
            measured = np.flatnonzero(bound <= limit)
            if not measured.size:
                continue
            gaps = clearance(corners[a][measured], corners[b][measured])
            k = int(np.argmin(gaps))
            if gaps[k] < best[0]:
                best = (float(gaps[k]), a, b, float(times[measured[k]] - data.start_time))
    return best


def mean_desired_length(data):
    """Return the mean desired length of the final formation's edges [m] (nan without)."""
    if data.desired_lengths is None or not data.desired_lengths.size:
        return math.nan
    final = data.final_edges if data.final_edges is not None else slice(None)
    return float(np.mean(data.desired_lengths[final]))


def strain_energy(data, strain=SHAPE_TOLERANCE):
    """
    Return the springs' potential energy with every edge stretched by ``strain`` [J].

    sum of k (strain DL)^2 / 2 over the edges: the energy scale of a shape held within
    that fraction of its lengths. Each k is read back from the bag, where each edge's
    energy is k (DL - |L|)^2 / 2 (eq. 4-29), at its largest free-length error.
    """
    if data.edge_energies is None or not data.edge_energies.size:
        return math.nan
    total = 0.0
    for k in range(data.desired_lengths.size):
        if data.final_edges is not None and not data.final_edges[k]:
            continue  # not in the final formation
        errors = np.nan_to_num(data.free_length_errors[:, k])
        j = int(np.argmax(np.abs(errors)))
        if errors[j] == 0.0:
            continue  # never stretched: its constant is unknown, and so is its share
        constant = 2.0 * data.edge_energies[j, k] / errors[j] ** 2
        total += 0.5 * constant * (strain * data.desired_lengths[k]) ** 2
    return total


def run_window(data):
    """Return the run's `settling.CruiseWindow` (the one window of every settled measure)."""
    t = data.energy_t - data.start_time if data.energy_t is not None else np.zeros(0)
    braking = braking_time(data)
    end = braking if braking is not None else (float(t[-1]) if t.size else 0.0)
    return cruise_window(t, free_length_error_rms(data), end, mean_desired_length(data))


def energy_oscillation(data, window):
    """
    Return the RMS of the detrended potential energy over the cruise window [J], or None.

    `settling.detrended`: the eq. 4-42 energy less its 5 s moving mean, so that what is
    measured is the swing about the slowly changing deformation a corner forces.
    """
    if data.potential_energy is None or not window.settled:
        return None
    grid, residual = detrended(data.energy_t - data.start_time, data.potential_energy)
    inside = window.contains(grid)
    return float(np.sqrt(np.mean(residual[inside] ** 2))) if inside.any() else None


# What `compute_metrics` measures and how, as ``metrics.json`` records it: one more
# whenever a metric is added or measured otherwise, so that the matrix report computes
# again the metrics of a run analysed by an older tree (`report._written_metrics`).
METRICS_VERSION = 1


def compute_metrics(data, vehicle=None, formation=None):
    """
    Return the metrics of a run as a plain dict (for ``metrics.json``).

    "Cruise" is the run's window (`run_window`): from its measured settling time to the
    start of the leader's final stop. ``vehicle`` (`VehicleParameters`, default the
    defaults) gives the bodies for the clearance. With the run's ``formation`` (the run
    folder's, `run_formation`), ``constants_set_live`` counts the formation constants
    the monitor took while the run went and ``edge_energy_record_error`` [J] is
    `live_constants.edge_energy_record_error`: the record against eq. 4-29 with them.
    The shape's measures (`shape_metrics`) are against ``formation`` (default: the shape
    at the start), None for a run with a formation change.
    """
    vehicle = vehicle or VehicleParameters()
    metrics = {'metrics_version': METRICS_VERSION, 'vehicles': data.vehicles,
               'leader': data.leader, 'messages_per_topic': data.counts}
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
        metrics.update(slowed_metrics(data))
    window = None
    if data.potential_energy is not None:
        window = run_window(data)
        cruise = window.contains(data.energy_t - data.start_time)
        pe = data.potential_energy
        metrics['settling_time'] = window.start
        metrics['cruise_end'] = window.end
        metrics['cruise_level'] = _finite(window.level)
        metrics['settling_limit'] = _finite(window.limit)
        metrics['potential_energy_peak'] = float(np.max(pe))
        metrics['potential_energy_final'] = float(pe[-1])
        metrics['potential_energy_mean_cruise'] = (
            float(np.mean(pe[cruise])) if cruise.any() else None)
        metrics['potential_energy_oscillation_cruise'] = energy_oscillation(data, window)
        errors = data.free_length_errors[cruise]
        errors = errors[~np.isnan(errors)]
        metrics['free_length_error_rms_cruise'] = (
            float(np.sqrt(np.mean(errors ** 2))) if errors.size else None)
        metrics['free_length_error_max_cruise'] = (
            float(np.max(np.abs(errors))) if errors.size else None)
        metrics['torsional_energy_peak'] = float(np.max(data.torsional_energy))
    distance, a, b = min_separation(data)
    metrics['min_separation'] = distance if math.isfinite(distance) else None
    metrics['min_separation_pair'] = [a, b] if a else None
    gap, a, b, when = min_body_clearance(data, vehicle)
    metrics['min_body_clearance'] = gap if math.isfinite(gap) else None
    metrics['min_body_clearance_pair'] = [a, b] if a else None
    metrics['min_body_clearance_time'] = when
    # the vehicles' repulsion potential (cfc_core.vehicle_repulsion): 0 while no two
    # bodies came within its sensing range
    metrics['vehicle_energy_peak'] = None if data.vehicle_energy is None else \
        float(np.max(data.vehicle_energy, initial=0.0))
    metrics['body'] = {'wheelbase': vehicle.wheelbase, 'body_width': vehicle.body_width,
                       'body_overhang': vehicle.body_overhang}
    if data.obstacles:
        metrics.update(obstacle_metrics(data, vehicle))
    if data.changes:
        metrics.update(change_metrics(data))
    # The shape against the run's formation; a change moves the places (change_metrics).
    metrics.update(shape_metrics(None if data.changes else run_shape(data, formation),
                                 window))
    if formation is not None and not data.changes:
        metrics['follower_max_lag'] = follower_lags(data, formation)
    if formation is not None:
        metrics['constants_set_live'] = sum(s.node == MONITOR for s in data.constant_sets)
        metrics['edge_energy_record_error'] = edge_energy_record_error(data, formation)
    return metrics


def slowed_metrics(data):
    """
    Return how long the leader said it was slowed, from its progress (at its rate).

    ``leader_paced_time`` [s]: below its profile for its formation (`cfc_core.pacing`);
    ``leader_yield_time`` [s]: slowing or waiting for an obstacle on its path
    (`cfc_core.yielding`). Each progress message stands for the time to the next.
    """
    progress = data.progress
    if len(progress) < 2:
        return {'leader_paced_time': 0.0, 'leader_yield_time': 0.0}
    spans = np.diff(progress[:, 0], append=progress[-1, 0])
    return {'leader_paced_time': float(np.sum(spans[progress[:, 5] > 0.5])),
            'leader_yield_time': float(np.sum(spans[progress[:, 6] >= 0.0]))}


def follower_lags(data, formation, rate=10.0):
    """
    Return {follower: {'lag', 'time'}}: its largest lag behind its place, and when.

    The lag is the pacing's (`cfc_core.pacing.formation_lags`: the distance from the
    follower back to its desired place along the leader's heading), from the recorded
    poses on a ``rate`` grid from the leader's start; negative: ahead of its place.
    """
    if formation.leader not in data.poses:
        return {}
    names = [name for name in formation.followers if name in data.poses]
    times = _grid(data, [formation.leader, *names], rate)
    times = times[times >= data.start_time]
    if not times.size or not names:
        return {}
    leader = data.poses[formation.leader]
    lx, ly = _interpolate(leader, times).T
    yaw = np.interp(times, leader[:, 0], np.unwrap(leader[:, 3]))
    positions = {name: _interpolate(data.poses[name], times) for name in names}
    series = [formation_lags(formation, (lx[k], ly[k], yaw[k]),
                             {name: positions[name][k] for name in names})
              for k in range(times.size)]
    lags = {}
    for name in names:
        lag = np.array([row[name] for row in series])
        k = int(np.argmax(lag))
        lags[name] = {'lag': float(lag[k]), 'time': float(times[k] - data.start_time)}
    return lags


def obstacle_clearances(data, vehicle, rate=100.0):
    """
    Return (t [s since the start], {vehicle: (N, obstacles) body clearances [m]}).

    Each vehicle's body (`cfc_core.obstacles.body_clearance`, the law the followers are
    repelled by) from each obstacle, on a grid of ``rate``.
    """
    times = _grid(data, data.vehicles, rate)
    present = obstacles_in_force(data, times)
    result = {}
    for name in data.vehicles:
        series = data.poses[name]
        x, y = _interpolate(series, times).T
        yaw = np.interp(times, series[:, 0], np.unwrap(series[:, 3]))
        result[name] = np.array([[body_clearance(xi, yi, wi, vehicle, obstacle)[0]
                                  if there else math.inf
                                  for obstacle, there in zip(data.obstacles, row)]
                                 for xi, yi, wi, row in zip(x, y, yaw, present)])
    return times - data.start_time, result


def obstacles_in_force(data, times):
    """
    Return (N, obstacles) booleans: whether each of ``data.obstacles`` is there then.

    The sets in force are the nodes' (`cfc_core.obstacles.ObstacleSchedule`), each from
    when it was recorded as applying; the first also before (the monitor's, as the run
    starts). ``times`` [s] in order.
    """
    present = np.zeros((len(times), len(data.obstacles)), dtype=bool)
    if not data.obstacle_sets:
        return present
    first, *later = data.obstacle_sets
    schedule = ObstacleSchedule(first[1])
    for start, obstacles in later:
        schedule.add(obstacles, int(round(start * 1e9)))
    columns = {obstacle: j for j, obstacle in enumerate(data.obstacles)}
    for i, t in enumerate(times):
        for obstacle in schedule.at(int(round(t * 1e9))):
            present[i, columns[obstacle]] = True
    return present


def obstacle_metrics(data, vehicle):
    """
    Return the obstacle metrics of a run with obstacles (a new result, not the seed's).

    ``min_obstacle_clearance`` (with its vehicle, obstacle number from 1 and time): the
    closest any body came to any obstacle. The *passage* is while the repulsion acts
    (the recorded repulsion potential is above zero): ``obstacle_passage`` [start, end],
    ``potential_energy_peak_obstacles`` the springs' largest energy in it (eq. 4-42),
    ``obstacle_energy_peak`` the repulsion's, and ``recovery_time`` how long after it the
    free-length error RMS took to return within ``recovery_limit`` and stay there for
    the hold time (None: not before the final stop). The limit is the settling rule's
    band (`settling`) about the level the RMS held in the hold time before the passage.
    """
    times, clearances = obstacle_clearances(data, vehicle)
    best = (math.inf, None, None, None)
    for name, gaps in clearances.items():
        if gaps.size:
            i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
            if gaps[i, j] < best[0]:
                best = (float(gaps[i, j]), name, int(j) + 1, float(times[i]))
    metrics = {'obstacles': obstacles_document(data.obstacles)['obstacles'],
               'min_obstacle_clearance': best[0] if math.isfinite(best[0]) else None,
               'min_obstacle_clearance_vehicle': best[1],
               'min_obstacle_clearance_obstacle': best[2],
               'min_obstacle_clearance_time': best[3]}
    if data.obstacle_energy is None:
        return metrics
    t = data.energy_t - data.start_time
    acting = np.nonzero(data.obstacle_energy > 0.0)[0]
    if not acting.size:
        metrics.update(obstacle_passage=None, potential_energy_peak_obstacles=None,
                       obstacle_energy_peak=0.0, recovery_time=None)
        return metrics
    first, last = int(acting[0]), int(acting[-1])
    rms = free_length_error_rms(data)
    # The band the shape returns to: the settling rule's, about the level it held in
    # the hold time before the passage (the run's own cruise level contains the passage).
    before = (t >= t[first] - SETTLING_HOLD) & (t < t[first])
    level = float(np.median(rms[before])) if before.any() else math.nan
    limit = level + max(SETTLING_BAND * level, SHAPE_TOLERANCE * mean_desired_length(data))
    after = t >= t[last]
    back = first_holding(t[after], rms[after], limit, run_window(data).end) \
        if math.isfinite(limit) else None
    metrics.update(
        obstacle_passage=[float(t[first]), float(t[last])],
        potential_energy_peak_obstacles=float(np.max(data.potential_energy[first:last + 1])),
        obstacle_energy_peak=float(np.max(data.obstacle_energy)),
        recovery_limit=_finite(limit),
        recovery_time=None if back is None else float(back - t[last]))
    return metrics


def change_metrics(data):
    """
    Return the metrics of a run with formation changes (a new result, not the seed's).

    ``changes``: each change's formation, start and end [s since the start]; for the
    last one, ``change_settling_time``: from its end until the free-length error RMS
    stays within the run's settling limit for the hold time (None: not before the final
    stop), and ``free_length_error_rms_after_change``, the RMS over the edges of the
    new formation from that instant to the final stop.
    """
    t = data.energy_t - data.start_time if data.energy_t is not None else np.zeros(0)
    changes = [{'formation': name, 'start': float(start - data.start_time),
                'end': float(end - data.start_time)} for start, end, name in data.changes]
    metrics = {'changes': changes}
    if not t.size:
        return metrics
    window = run_window(data)
    end = changes[-1]['end']
    after = t >= end
    rms = free_length_error_rms(data)
    back = first_holding(t[after], rms[after], window.limit, window.end) \
        if math.isfinite(window.limit) else None
    metrics['change_settling_time'] = None if back is None else float(back - end)
    if back is not None:
        inside = (t >= back) & (t <= window.end)
        metrics['free_length_error_rms_after_change'] = (
            float(np.sqrt(np.mean(rms[inside] ** 2))) if inside.any() else None)
    return metrics


def _finite(value):
    return float(value) if value is not None and math.isfinite(value) else None


# -- measures of the seed's claims (cfc-matrix report, cfc-bag compare) ----------------

# Orientation errors are evaluated on a grid of this rate [Hz].
ORIENTATION_RATE = 10.0
# A run folder's config.yaml read with libyaml's parser when PyYAML has it (the same
# documents, about 8 times faster: the report reads two of each run's).
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def run_formation(bag_folder):
    """
    Return the Formation a recorded run started with, from its run folder, or None.

    The run folder (the bag's parent) holds ``config.yaml`` with the formation document
    as its file held it when the run started (``formation_document``): never the file
    itself, which may have been edited since or not be on this machine. None when there
    is no such record (a bag copied alone, a run recorded before the record held it).
    """
    config = Path(bag_folder).resolve().parent / 'config.yaml'
    try:
        with open(config) as handle:
            document = yaml.load(handle, Loader=_YAML_LOADER)  # noqa: S506 (a SafeLoader)
        document = document['formation_document']
        return build_formation(document, source=f'{config}: formation_document')
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def run_vehicle(bag_folder):
    """
    Return the VehicleParameters a recorded run used, from its run folder, or None.

    From ``vehicle_parameters`` in the run folder's ``config.yaml`` (a run recorded
    before the body overhang existed gets its default); None when there is no such file
    or it cannot be read.
    """
    config = Path(bag_folder).resolve().parent / 'config.yaml'
    try:
        with open(config) as handle:
            values = yaml.load(handle, Loader=_YAML_LOADER)['vehicle_parameters']  # noqa: S506
        return VehicleParameters(**values)
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def start_formation(data):
    """
    Return a Formation whose desired places are where the vehicles stood at the start.

    The fallback of `orientation_errors` when the run's formation file is not at hand:
    the runs start in formation with small spacing errors and no heading error (seed
    ch. 6), so the shape at the start differs from the desired one by those errors only.
    """
    leader = data.poses[data.leader]
    x0, y0, yaw0 = leader[0, 1:4]
    cos_yaw, sin_yaw = math.cos(yaw0), math.sin(yaw0)
    positions = {}
    for name, series in data.poses.items():
        dx, dy = series[0, 1] - x0, series[0, 2] - y0
        positions[name] = (cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy)
    return Formation(name='start', leader=data.leader, positions=positions, edges=())


def run_shape(data, formation=None, rate=ORIENTATION_RATE):
    """
    Return the formation's shape over the run (`shape.ShapeSeries`), or None.

    At every instant of a ``rate`` grid over the time all its vehicles were recorded,
    their positions (interpolated from their poses) and the leader's heading (its pose's
    yaw) give each follower's follow-angle error and side and the rotation that fits them
    (`shape.shape_series`); times are since the leader's start. ``formation`` is the
    run's (default `start_formation`: the shape at the start). None when the poses of the
    leader or of every follower are missing.
    """
    formation = formation or (start_formation(data) if data.leader in data.poses else None)
    names = [formation.leader] + list(formation.followers) if formation else []
    if not formation or not formation.followers or any(n not in data.poses for n in names):
        return None
    start = max(data.poses[name][0, 0] for name in names)
    end = min(data.poses[name][-1, 0] for name in names)
    times = np.arange(start, end, 1.0 / rate) if end > start else np.array([start])
    positions = {name: _interpolate(data.poses[name], times) for name in names}
    leader = data.poses[formation.leader]
    heading = np.interp(times, leader[:, 0], np.unwrap(leader[:, 3]))
    return shape_series(formation, times - data.start_time, positions, heading)


def orientation_errors(data, formation=None, rate=ORIENTATION_RATE):
    """
    Return the rotation of the formation's shape about the leader over time.

    `run_shape`'s rotation: the least-squares angle of the rotation about the leader
    from the desired offsets, turned by the leader's heading, to the actual ones
    (`cfc_core.energy.orientation_fit`), unwrapped, so that a shape that turns round
    keeps growing past pi; NaN where no rotation fits the followers (a fold,
    `shape.FIT_MIN`).

    Parameters
    ----------
    data : RunData
        The run.
    formation : Formation, optional
        The run's formation; default: `start_formation` (the shape at the start).
    rate : float
        Rate of the grid of instants [Hz].

    Returns
    -------
    tuple of numpy.ndarray
        Times since the leader's start [s] and orientation errors [rad].

    """
    found = run_shape(data, formation, rate)
    if found is None:
        return np.zeros(0), np.zeros(0)
    return found.t, found.rotation


def orientation_drift(t, angles, window=20.0):
    """
    Return how much the shape's rotation grew over a run [rad].

    The mean of ``|angle|`` over the last ``window`` seconds minus its mean over the first
    ``window`` seconds after the leader's start (t >= 0), over the instants where a
    rotation fits (NaN elsewhere). Positive when the shape ends more rotated than it
    started: it turned away from the leader's heading.
    """
    moving = (t >= 0.0) & np.isfinite(angles)
    t, magnitude = t[moving], np.abs(angles[moving])
    if t.size == 0:
        return math.nan
    first = magnitude[t <= t[0] + window]
    last = magnitude[t >= t[-1] - window]
    return float(np.mean(last) - np.mean(first))


LATE_WINDOW = 20.0  # [s] the end of the cruise, where a drifting error has drifted to


def shape_metrics(shape, cruise=None):
    """
    Return the measures of the shape (`run_shape`) after the leader's start, as a dict.

    Over the instants where a rotation fits: ``orientation_error_max`` and
    ``orientation_error_final`` [rad], ``orientation_error_max_cruise`` [rad] (in the
    ``cruise`` window, a `settling.CruiseWindow`) and ``orientation_error_drift`` [rad]
    (`orientation_drift`). Of the followers' follow-angle errors:
    ``follow_angle_error_rms_cruise`` and ``follow_angle_error_max_cruise`` [rad] (RMS and
    largest over the cruise and the followers), ``follow_angle_error_late`` [rad] (RMS
    over the cruise's last `LATE_WINDOW` seconds: where a drift has taken it). Of the
    shape's loss:
    ``shape_lost_time`` [s], the longest stretch with a follower on the wrong side of the
    leader or no rotation fitting (`shape.ShapeSeries.lost`), and the same for each
    cause (``wrong_side_time``, ``unfit_time``). Of the corners (`shape.corners`):
    ``corners``, [{start, end, peak, recovery}] with the peak of the followers' RMS
    error and the recovery within `ORIENTATION_HELD` (`shape.corner_lag`, None: not
    before the next corner), their summary ``corner_peak_mean`` [rad],
    ``corners_recovered`` (the fraction that did) and ``corner_recovery_median`` [s], and
    ``held_fraction_after_corner``, the fraction of the cruise from the first corner on
    with that error within `ORIENTATION_HELD`. None where there is nothing to measure
    (no poses, no cruise, no corner).
    """
    keys = ('orientation_error_max', 'orientation_error_final', 'orientation_error_max_cruise',
            'orientation_error_drift', 'follow_angle_error_rms_cruise',
            'follow_angle_error_max_cruise', 'follow_angle_error_late', 'shape_lost_time',
            'wrong_side_time', 'unfit_time', 'held_fraction_after_corner', 'corner_peak_mean',
            'corners_recovered', 'corner_recovery_median')
    metrics = dict.fromkeys(keys)
    metrics['corners'] = []
    if shape is None:
        return metrics
    t = shape.t
    moving = t >= 0.0
    claimed = moving & np.isfinite(shape.rotation)
    if claimed.any():
        metrics['orientation_error_max'] = float(np.max(np.abs(shape.rotation[claimed])))
        metrics['orientation_error_final'] = float(shape.rotation[claimed][-1])
        metrics['orientation_error_drift'] = _finite(orientation_drift(t, shape.rotation))
    inside = cruise.contains(t) if cruise is not None else np.zeros(t.shape, dtype=bool)
    if (inside & claimed).any():
        metrics['orientation_error_max_cruise'] = float(
            np.max(np.abs(shape.rotation[inside & claimed])))
    if inside.any():
        errors = shape.errors[inside]
        metrics['follow_angle_error_rms_cruise'] = float(np.sqrt(np.mean(errors ** 2)))
        metrics['follow_angle_error_max_cruise'] = float(np.max(np.abs(errors)))
        late = inside & (t >= t[inside][-1] - LATE_WINDOW)
        metrics['follow_angle_error_late'] = float(np.sqrt(np.mean(shape.errors[late] ** 2)))
    lost, sides = shape.lost, np.any(shape.wrong_side, axis=1)
    metrics['shape_lost_time'] = longest(t[moving], lost[moving])
    metrics['wrong_side_time'] = longest(t[moving], sides[moving])
    metrics['unfit_time'] = longest(t[moving], lost[moving] & ~sides[moving])
    spans = [span for span in corners(t, shape.heading) if span[0] >= 0.0]
    error = shape.error
    lags = corner_lag(t, error, spans, ORIENTATION_HELD)
    metrics['corners'] = [{'start': lag.start, 'end': lag.end, 'peak': lag.peak,
                           'recovery': lag.recovery} for lag in lags]
    if lags:
        recovered = [lag.recovery for lag in lags if lag.recovery is not None]
        metrics['corner_peak_mean'] = float(np.mean([lag.peak for lag in lags]))
        metrics['corners_recovered'] = len(recovered) / len(lags)
        metrics['corner_recovery_median'] = (float(np.median(recovered)) if recovered
                                             else None)
    if spans and inside.any():
        after = inside & (t >= spans[0][0])
        if after.any():
            metrics['held_fraction_after_corner'] = float(
                np.mean(error[after] <= ORIENTATION_HELD))
    return metrics


def free_length_error_rms(data):
    """Return the RMS over the edges of DL - |L| at every energy sample [m]."""
    if data.free_length_errors is None or not data.free_length_errors.size:
        return np.zeros(0)
    return np.sqrt(np.nanmean(data.free_length_errors ** 2, axis=1))


def leader_speed(data, smoothing=0.5):
    """
    Return the leader's speed over time: measured, or from its recorded positions.

    The speed its odometry carries when the bag has it; else (an older bag) the
    distance between consecutive poses over their time step, averaged over a moving
    window of ``smoothing`` seconds. Returns times since the leader's start [s] and
    speeds [m/s].
    """
    speeds = data.speeds.get(data.leader)
    if speeds is not None and len(speeds) >= 3:
        return speeds[:, 0] - data.start_time, speeds[:, 1]
    poses = data.poses.get(data.leader)
    if poses is None or len(poses) < 3:
        return np.zeros(0), np.zeros(0)
    steps = np.diff(poses[:, 0])
    keep = steps > 0.0
    t = 0.5 * (poses[1:, 0] + poses[:-1, 0])[keep]
    speed = np.hypot(np.diff(poses[:, 1]), np.diff(poses[:, 2]))[keep] / steps[keep]
    width = max(1, int(round(smoothing / np.median(steps[keep]))))
    speed = np.convolve(speed, np.ones(width) / width, mode='same')
    return t - data.start_time, speed


def braking_time(data, fraction=0.95):
    """
    Return when the leader began its final stop [s since its start], or None.

    The last instant at which the leader's speed (`leader_speed`) was at least
    ``fraction`` of its top speed: the end of its last stretch at cruise speed, after
    which the speed profile slows it to rest at the last waypoint.
    """
    t, speed = leader_speed(data)
    if not t.size or not np.max(speed) > 0.0:
        return None
    return float(t[np.nonzero(speed >= fraction * np.max(speed))[0][-1]])


def pose_recording(data):
    """
    Return how completely the vehicles' poses were recorded after the leader's start.

    Returns (lowest rate [Hz], longest gap [s]) over the vehicles: each vehicle's pose
    count from the leader's start to its last pose over that time, and the longest time
    between two consecutive poses. The vehicles publish at 100 Hz: a lower rate or a
    longer gap means poses were lost or published late (a machine too loaded to keep up
    in real time). (None, None) without poses after the start.
    """
    rates, gaps = [], []
    for series in data.poses.values():
        t = series[series[:, 0] >= data.start_time, 0]
        if t.size < 2 or t[-1] <= t[0]:
            continue
        rates.append((t.size - 1) / (t[-1] - t[0]))
        gaps.append(float(np.max(np.diff(t))))
    return (min(rates), max(gaps)) if rates else (None, None)


def claim_metrics(data, formation=None, vehicle=None, computed=None):
    """
    Return `compute_metrics` with the measures the seed's claims need added.

    Added keys: ``energies_finite`` (every energy sample finite), ``strain_energy``
    (`strain_energy`: the energy of a shape held within `SHAPE_TOLERANCE`),
    ``mean_desired_length`` [m], ``pose_rate_min`` [Hz] and ``pose_gap_max`` [s]
    (`pose_recording`). ``computed``: `compute_metrics` of this run as the run wrote it
    (its ``metrics.json``), which is then not computed again.
    """
    metrics = (compute_metrics(data, vehicle, formation) if computed is None
               else dict(computed))
    metrics['energies_finite'] = bool(
        data.potential_energy is not None and data.potential_energy.size
        and np.all(np.isfinite(data.potential_energy))
        and np.all(np.isfinite(data.torsional_energy)))
    metrics['strain_energy'] = _finite(strain_energy(data))
    metrics['mean_desired_length'] = _finite(mean_desired_length(data))
    metrics['pose_rate_min'], metrics['pose_gap_max'] = pose_recording(data)
    return metrics
