"""The vehicles' odometry as CDR bytes: the same bytes as rclpy's, the same numbers back."""

import math
import random
import struct

from cfc_common.conversions import odometry_of
from cfc_common.messages import odometry_message
from cfc_common.odometry_wire import frame_of_cdr, odometry_of_cdr, OdometryWriter
from cfc_core.frames import IDENTITY, start_frame
from cfc_core.vehicle_core import VehicleSample
from nav_msgs.msg import Odometry
import pytest
from rclpy.serialization import deserialize_message, serialize_message


def samples(count, seed):
    generator = random.Random(seed)
    for _ in range(count):
        yield VehicleSample(
            t_ns=generator.randrange(0, 2**31 * 10**9), x=generator.uniform(-1e4, 1e4),
            y=generator.uniform(-1e4, 1e4), yaw=generator.uniform(-math.pi, math.pi),
            speed=generator.uniform(-3.0, 3.0), steering_angle=0.1,
            yaw_rate=generator.uniform(-1.0, 1.0), steering_rate=0.0,
            commanded_throttle_force=0.0, throttle_force=0.0, friction_force=0.0,
            generalized_mass=1.0, command_timed_out=False, dropped_commands=0)


# Names of every length modulo 8: the strings shift the alignment of what follows.
@pytest.mark.parametrize('vehicle', ['f', 'f1', 'f12', 'lead', 'f1234', 'leader', 'f123456',
                                     'follower', 'follower_12'])
def test_the_bytes_are_rclpys_and_read_back_to_the_same_numbers(vehicle):
    origin = start_frame(25.0, -7.5, 2.0)
    write = OdometryWriter(vehicle, origin)
    for sample in samples(40, vehicle):
        data = write(sample)
        message = odometry_message(sample, vehicle, origin)
        expected = serialize_message(message)
        assert len(data) == len(expected)
        assert deserialize_message(data, Odometry) == message
        assert (message.header.frame_id, message.child_frame_id) == (
            f'{vehicle}/odom', f'{vehicle}/base_link')
        assert frame_of_cdr(data) == frame_of_cdr(expected) == f'{vehicle}/odom'.encode()
        # rclpy leaves its padding bytes as it found them; the writer writes zeros.
        assert all(data[i] == 0 for i, (a, b) in enumerate(zip(data, expected)) if a != b)
        assert odometry_of_cdr(data) == odometry_of(message)
        assert odometry_of_cdr(expected) == odometry_of(message)
        # In the odom frame; composed with map -> odom, the map pose again.
        t_ns, x, y, yaw, speed = odometry_of_cdr(data)
        assert origin.to_parent(x, y, yaw) == pytest.approx(
            (sample.x, sample.y, math.remainder(sample.yaw, math.tau)), abs=1e-9)
        assert (t_ns, speed) == (sample.t_ns, sample.speed)


def test_at_the_start_the_odometry_is_at_the_odom_frames_origin():
    origin = start_frame(-3.0, 4.0, -2.5)
    start = next(samples(1, 's'))._replace(x=-3.0, y=4.0, yaw=-2.5)
    _, x, y, yaw, _ = odometry_of_cdr(OdometryWriter('f1', origin)(start))
    assert (x, y) == (0.0, 0.0) and yaw == pytest.approx(0.0, abs=1e-15)
    # ... and with the identity, the map pose itself, to the bit but for the quaternion.
    _, x, y, yaw, _ = odometry_of_cdr(OdometryWriter('f1', IDENTITY)(start))
    assert (x, y) == (-3.0, 4.0) and yaw == pytest.approx(-2.5, abs=1e-15)


def test_non_finite_values_survive_the_round_trip():
    sample = next(samples(1, 'x'))._replace(x=math.nan, y=math.inf, speed=-math.inf)
    for origin in (IDENTITY, start_frame(3.0, -1.0, 0.4)):
        t_ns, x, y, _, speed = odometry_of_cdr(OdometryWriter('f1', origin)(sample))
        # Through the frame's rotation a non-finite coordinate stays non-finite (inf may
        # become NaN: inf * 0 is): the readers drop the state either way.
        assert t_ns == sample.t_ns and not math.isfinite(x) and not math.isfinite(y)
        assert speed == -math.inf


def test_big_endian_bytes_are_read_too():
    # frame 'map', child 'f1/base_link': the layout of a big-endian writer.
    payload = struct.pack('>iII', 12, 345, 4) + b'map\x00' + struct.pack('>I', 13) \
        + b'f1/base_link\x00' + b'\x00' * 7  # to offset 40, a multiple of 8
    payload += struct.pack('>7d', 1.5, -2.5, 0.0, 0.0, 0.0, math.sin(0.25), math.cos(0.25))
    payload += b'\x00' * 288 + struct.pack('>d', 1.75) + b'\x00' * (5 * 8 + 288)
    t_ns, x, y, yaw, speed = odometry_of_cdr(b'\x00\x00\x00\x00' + payload)
    assert (t_ns, x, y, speed) == (12_000_000_345, 1.5, -2.5, 1.75)
    assert yaw == pytest.approx(0.5)
    assert frame_of_cdr(b'\x00\x00\x00\x00' + payload) == b'map'


def test_rows_read_at_once_are_the_rows_read_one_by_one():
    # Messages of many layouts interleaved, as in a bag: vehicles of four name lengths
    # (their odom frames at two origins), the big-endian message above, and one with
    # bytes after its end (read one by one: its tail is not where the layout puts it).
    from cfc_common.odometry_wire import odometry_rows
    messages = []
    for k, sample in enumerate(samples(120, 'rows')):
        vehicle = ['f', 'f12', 'leader', 'follower_12'][k % 4]
        origin = start_frame(3.0, -1.0, 0.4) if k % 3 else IDENTITY
        messages.append(OdometryWriter(vehicle, origin)(sample))
    big = b'\x00\x00\x00\x00' + struct.pack('>iII', 12, 345, 4) + b'map\x00' \
        + struct.pack('>I', 13) + b'f1/base_link\x00' + b'\x00' * 7 \
        + struct.pack('>7d', 1.5, -2.5, 0.0, 0.0, 0.0, math.sin(0.25), math.cos(0.25)) \
        + b'\x00' * 288 + struct.pack('>d', 1.75) + b'\x00' * (5 * 8 + 288)
    messages[7:7] = [big, messages[3] + b'\x00' * 8, big]
    rows, frames = odometry_rows(messages)
    for k, data in enumerate(messages):
        t_ns, x, y, yaw, speed = odometry_of_cdr(data)
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        assert rows[k].tolist() == [sec + nanosec * 1e-9, x, y, yaw, speed], k
    # every row once, under its own frame, in the messages' order
    assert sorted(int(k) for _, indices in frames for k in indices) == list(range(len(messages)))
    for frame, indices in frames:
        assert list(indices) == sorted(indices)
        assert all(frame_of_cdr(messages[k]) == frame for k in indices)
    assert len(frames) == 4 + 2  # four vehicles' layouts, the big one, the odd one
    assert odometry_rows([])[0].shape == (0, 5)
    with pytest.raises(struct.error):
        odometry_rows([messages[0][:40]])
