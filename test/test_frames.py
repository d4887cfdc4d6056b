"""REP-105 frames: map -> <v>/odom -> <v>/base_link, composed as the nodes and the bags do."""

import cmath
import math

from cfc_analysis.analysis import compute_metrics, read_run
from cfc_bag.bag import BagError, BagWriter
from cfc_bringup.experiment import load_experiment
from cfc_bringup.run_main import main as run_main
from cfc_common.conversions import DroppedInputs, map_transforms_of
from cfc_common.map_odometry import MapOdometry
from cfc_common.messages import odometry_message, static_transform_message
from cfc_common.odometry_wire import OdometryWriter
from cfc_common.topics import TF_STATIC_TOPIC
from cfc_core.frames import (Frame, FrameChain, IDENTITY, MAP_FRAME, start_frame,
                             wrap_angle)
from cfc_core.geometry import transmitted_yaw
from cfc_core.vehicle_core import VehicleSample
from helpers.cli import call_main
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from test_system import experiment_file
from tf2_msgs.msg import TFMessage
import yaml


def test_a_quarter_turn_frame_maps_its_axes_to_the_parents():
    frame = Frame(10.0, -2.0, math.pi / 2)
    # The child's x axis is the parent's y axis; its origin is (10, -2).
    assert frame.to_parent(0.0, 0.0, 0.0) == (10.0, -2.0, math.pi / 2)
    x, y, yaw = frame.to_parent(3.0, 0.0, 0.0)
    assert (x, y, yaw) == pytest.approx((10.0, 1.0, math.pi / 2), abs=1e-12)
    x, y, yaw = frame.to_parent(0.0, 4.0, math.pi)
    assert (x, y) == pytest.approx((6.0, -2.0), abs=1e-12)
    assert yaw == pytest.approx(-math.pi / 2)  # pi/2 + pi, wrapped
    assert frame.from_parent(10.0, 1.0, math.pi / 2) == pytest.approx((3.0, 0.0, 0.0),
                                                                      abs=1e-12)


def test_from_parent_undoes_to_parent():
    generator = np.random.default_rng(7)
    for _ in range(200):
        frame = Frame(*generator.uniform(-500, 500, 2), generator.uniform(-math.pi, math.pi))
        pose = (*generator.uniform(-500, 500, 2), generator.uniform(-math.pi, math.pi))
        back = frame.to_parent(*frame.from_parent(*pose))
        assert back[:2] == pytest.approx(pose[:2], abs=1e-9)
        assert abs(wrap_angle(back[2] - pose[2])) < 1e-12


def test_the_identity_leaves_a_map_pose_as_it_is_to_the_bit():
    for pose in ((1.25, -3.5, 0.3), (-1e4, 7e3, -math.pi), (0.1, 0.2, math.pi)):
        assert IDENTITY.to_parent(*pose) == pose


def test_wrap_angle_keeps_minus_pi_to_pi_and_arrays_get_the_same_bits():
    angles = np.array([0.0, 3.0, 3.5, -3.5, 7.0, -7.0, 100.0, math.pi, -math.pi])
    wrapped = wrap_angle(angles)
    assert np.all(np.abs(wrapped) <= math.pi)
    assert np.allclose(np.sin(wrapped), np.sin(angles)) and np.allclose(
        np.cos(wrapped), np.cos(angles))
    assert [wrap_angle(float(a)) for a in angles] == list(wrapped)
    assert wrap_angle(3.0) == 3.0 and wrap_angle(math.pi) == math.pi


def test_series_and_single_poses_compose_to_the_same_bits():
    frame = start_frame(31.0, -12.5, 2.2)
    generator = np.random.default_rng(3)
    xs, ys = generator.uniform(-100, 100, (2, 50))
    yaws = generator.uniform(-math.pi, math.pi, 50)
    series = frame.to_parent(xs, ys, yaws)
    for i in range(50):
        assert frame.to_parent(float(xs[i]), float(ys[i]), float(yaws[i])) == (
            series[0][i], series[1][i], series[2][i])


def test_a_start_frame_holds_the_heading_its_quaternion_carries():
    frame = start_frame(1.0, 2.0, 0.7)
    assert frame.yaw == transmitted_yaw(0.7)
    (name, x, y, yaw), = map_transforms_of(static_transform_message('f1', (1.0, 2.0, 0.7)))
    assert name == 'f1/odom' and Frame(x, y, yaw) == frame


def test_the_chain_holds_poses_until_their_frame_comes_in_order():
    chain = FrameChain(limit=3)
    assert chain.get(MAP_FRAME) == IDENTITY and chain.get('f1/odom') is None
    assert chain.hold('f1/odom', 'a') is True
    assert chain.hold('f1/odom', 'b') is False
    assert chain.hold('f2/odom', 'z') is True
    assert chain.take('f1/odom', 1.0, 2.0, 0.0) == ['a', 'b']
    assert chain.get('f1/odom') == Frame(1.0, 2.0, 0.0)
    assert chain.take('f1/odom', 5.0, 2.0, 0.0) == []  # a later transform replaces it
    assert chain.get('f1/odom') == Frame(5.0, 2.0, 0.0)
    for item in 'wxy':
        chain.hold('f2/odom', item)
    assert chain.dropped == 1  # 'z', the oldest, made room
    assert chain.take('f2/odom', 0.0, 0.0, 1.0) == ['w', 'x', 'y']


def test_map_transforms_of_keeps_map_parents_and_refuses_a_bad_one():
    message = static_transform_message('f1', (1.0, 2.0, 0.5))
    other = static_transform_message('f2', (3.0, 4.0, 0.0))
    other.transforms[0].header.frame_id = 'f2/base_link'  # not from map: not an odom frame
    message.transforms.append(other.transforms[0])
    rooted = static_transform_message('f3', (5.0, 6.0, 0.0))
    rooted.transforms[0].header.frame_id = '/map'
    rooted.transforms[0].child_frame_id = '/f3/odom'
    message.transforms.append(rooted.transforms[0])
    assert [entry[:3] for entry in map_transforms_of(message)] == [
        ('f1/odom', 1.0, 2.0), ('f3/odom', 5.0, 6.0)]
    bad = static_transform_message('f1', (math.nan, 2.0, 0.5))
    with pytest.raises(ValueError, match=r'^/tf_static: transforms\[1\] \(f1/odom\)'):
        map_transforms_of(bad)
    zero = static_transform_message('f1', (1.0, 2.0, 0.5))
    zero.transforms[0].transform.rotation.w = 0.0
    zero.transforms[0].transform.rotation.z = 0.0
    with pytest.raises(ValueError, match='non-zero quaternion'):
        map_transforms_of(zero)


class _Node:
    """What MapOdometry takes of a node: its subscriptions and its log."""

    def __init__(self):
        self.callbacks, self.lines = {}, []

    def create_subscription(self, _type, topic, callback, _qos):
        self.callbacks[topic] = callback

    def get_logger(self):
        return self

    def info(self, line, **_):
        self.lines.append(('info', line))

    warning = info


def _sample(t_s, x, y, yaw):
    return VehicleSample(int(t_s * 1e9), x, y, yaw, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                         False, 0)


def test_map_odometry_holds_what_comes_before_its_transform_and_drops_a_bad_one():
    node, dropped = _Node(), DroppedInputs()
    odometry = MapOdometry(node, dropped)
    taken = []
    read = odometry.reader('/f1/odom', taken.append)
    start = (20.0, -5.0, 1.0)
    origin = start_frame(*start)
    write = OdometryWriter('f1', origin)
    first, second = _sample(0.0, *start), _sample(0.01, 20.5, -4.5, 1.1)
    read(write(first))
    read(write(second))
    assert taken == []  # held: no map -> f1/odom yet
    bad = static_transform_message('f1', (math.inf, 0.0, 0.0))
    node.callbacks[TF_STATIC_TOPIC](bad)
    assert taken == [] and dropped.counts == {TF_STATIC_TOPIC: 1}
    node.callbacks[TF_STATIC_TOPIC](static_transform_message('f1', start))
    assert [state[0] for state in taken] == [0, 10_000_000]  # in the order they came
    for state, sample in zip(taken, (first, second)):
        assert state[1:4] == pytest.approx((sample.x, sample.y, sample.yaw), abs=1e-12)
        assert state[1:4] == origin.transmitted(sample.x, sample.y, sample.yaw)
        assert state[4] == 1.5
    read(write(_sample(0.02, 21.0, -4.0, 1.2)))  # known now: at once
    assert len(taken) == 3
    # Odometry in map (an old layout, a driver that localises itself) needs no transform.
    in_map = odometry_message(_sample(0.0, 7.0, 8.0, 0.5), 'leader', IDENTITY)
    in_map.header.frame_id = 'map'
    read(serialize_message(in_map))
    assert taken[-1][1:3] == (7.0, 8.0)
    # Odometry without a frame has no pose: dropped and counted on its topic.
    in_map.header.frame_id = ''
    read(serialize_message(in_map))
    assert len(taken) == 4 and dropped.counts == {TF_STATIC_TOPIC: 1, '/f1/odom': 1}
    assert 'without a header.frame_id' in dropped.warning()


def _old_layout(new, old, to_map=True):
    """
    Copy the bag in ``new`` to ``old`` as the layout before the odom frames wrote it.

    Each odometry message's pose put in map by complex numbers (z = z0 + e^(i yaw0) z',
    not `cfc_core.frames`), its frame ``map``; no ``/tf_static``. Without ``to_map`` the
    odometry is left in its odom frames (a bag that lost its ``/tf_static``).
    """
    origins = {}
    with open(next(new.glob('*.mcap')), 'rb') as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            if channel.topic == TF_STATIC_TOPIC:
                for entry in deserialize_message(message.data, TFMessage).transforms:
                    t, q = entry.transform.translation, entry.transform.rotation
                    origins[entry.child_frame_id] = (complex(t.x, t.y),
                                                     2.0 * math.atan2(q.z, q.w))
    writer = BagWriter(str(old), flush_period=0.0)
    entries = {}
    with open(next(new.glob('*.mcap')), 'rb') as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            if channel.topic == TF_STATIC_TOPIC:
                continue
            if channel.topic not in entries:
                entries[channel.topic] = writer.add_topic(
                    channel.topic, schema.name,
                    yaml.safe_load(channel.metadata['offered_qos_profiles']),
                    channel.metadata['topic_type_hash'])
            data = message.data
            if schema.name == 'nav_msgs/msg/Odometry' and to_map:
                odometry = deserialize_message(data, Odometry)
                z0, yaw0 = origins[odometry.header.frame_id]
                pose = odometry.pose.pose
                yaw = 2.0 * math.atan2(pose.orientation.z, pose.orientation.w) + yaw0
                z = z0 + cmath.exp(1j * yaw0) * complex(pose.position.x, pose.position.y)
                pose.position.x, pose.position.y = z.real, z.imag
                pose.orientation.z, pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
                odometry.header.frame_id = 'map'
                data = serialize_message(odometry)
            writer.write(entries[channel.topic], data, message.log_time, message.publish_time)
    writer.close()


@pytest.mark.system
def test_a_run_reads_in_map_and_a_bag_of_the_old_frames_reads_the_same(tmp_path):
    trajectory = tmp_path / 'diagonal.yaml'  # a start heading of 45 deg: rotated odom frames
    trajectory.write_text('frame_id: map\nwaypoints: [[0, 0], [40, 40], [80, 40]]\n')
    path = experiment_file(tmp_path, trajectory=str(trajectory), time_limit=6)
    code, _, err = call_main(run_main, 'cfc-run', path, '--engine', 'direct', '--no-progress')
    assert code == 0, err
    new = tmp_path / 'run' / 'bag'
    data = read_run(str(new))
    starts = load_experiment(path).initial_poses()
    # At the start every vehicle is where the run put it, 45 deg to the map's x axis.
    for name, series in data.poses.items():
        assert series[0, 3] == pytest.approx(math.pi / 4, abs=1e-12), name
        assert series[0, 1:3] == pytest.approx(starts[name][:2], abs=1e-12), name
        assert starts[name][2] == pytest.approx(math.pi / 4, abs=1e-12)
    old = tmp_path / 'old'
    _old_layout(new, old)
    before = read_run(str(old))
    assert TF_STATIC_TOPIC not in before.counts and data.counts[TF_STATIC_TOPIC] == 3
    assert list(before.poses) == list(data.poses) == ['leader', 'f1', 'f2']
    for name in data.poses:
        assert np.allclose(before.poses[name], data.poses[name], rtol=0, atol=1e-9), name
        assert np.array_equal(before.speeds[name], data.speeds[name])
    _old_layout(new, tmp_path / 'lost', to_map=False)
    with pytest.raises(BagError, match=r'lost: the odometry of \w+ is in \w+/odom, and '
                                       r'/tf_static holds no transform map -> \w+/odom$'):
        read_run(str(tmp_path / 'lost'))
    metrics, old_metrics = compute_metrics(data), compute_metrics(before)
    for key in ('min_separation', 'potential_energy_final', 'min_body_clearance',
                'orientation_error_final'):
        assert old_metrics[key] == pytest.approx(metrics[key], abs=1e-6), key
