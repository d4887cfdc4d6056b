"""
The recorder: every message of a known burst recorded, and what its own loop serves.

Real processes (the recorder as a run starts it, a publisher) for the burst; in process
with a private context for the loop (simulated log times, lockstep acknowledgements,
parameter services, a topic of two publishers); the bag writer's memory over many
flushes.

No timing is asserted: throughput is the benchmark's (scripts/benchmark-recorder).
"""

from contextlib import contextmanager
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc

from builtin_interfaces.msg import Time
from cfc_bag.bag import BagWriter, qos_to_dict, recover_bag
from cfc_bag.msgdefs import type_hash
from cfc_bringup.recorder import Recorder, RecorderLoop
from cfc_msgs.msg import StepAck
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
import yaml

BURST = 600  # messages per topic
TOPICS = ['/burst/a', '/burst/b', '/burst/c']
SHARED = '/burst/shared'  # two publishers
HIDDEN = '/_burst/hidden'

# A publisher process: waits until the recorder has matched every topic, sends BURST
# poses on each (pose.position.x = index), waits until the recorder has acknowledged
# them all (reliable, a history that holds the whole burst), then exits.
PUBLISHER = f"""
import sys, time
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node('burst_publisher')
qos = QoSProfile(depth={BURST}, reliability=ReliabilityPolicy.RELIABLE)
publishers = [node.create_publisher(PoseStamped, t, qos) for t in {TOPICS!r}]
shared = [node.create_publisher(PoseStamped, {SHARED!r}, qos) for _ in range(2)]
hidden = node.create_publisher(PoseStamped, {HIDDEN!r}, qos)
end = time.monotonic() + 60
while any(p.get_subscription_count() < 1 for p in publishers + shared):
    if time.monotonic() > end:
        sys.exit('the recorder never subscribed')
    time.sleep(0.05)
for index in range({BURST}):
    message = PoseStamped()
    message.header.frame_id = 'map'
    message.pose.position.x = float(index)
    for publisher in publishers + shared + [hidden]:
        publisher.publish(message)
for publisher in publishers + shared:
    if not publisher.wait_for_all_acked(Duration(seconds=30)):
        sys.exit('not every message was acknowledged')
print('sent', flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def start_recorder(folder, env):
    return subprocess.Popen([sys.executable, '-m', 'cfc_bringup.record_main', str(folder)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def stop(process, sig):
    process.send_signal(sig)
    try:
        _, err = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
    return process.returncode, err


def record_burst(folder, env, sig, settle=0.0):
    """Record the PUBLISHER's burst, wait ``settle`` s, stop the recorder with ``sig``."""
    recorder = start_recorder(folder, env)
    try:
        publisher = subprocess.run([sys.executable, '-c', PUBLISHER], env=env,
                                   capture_output=True, text=True, timeout=120)
        time.sleep(settle)
    finally:
        code, err = stop(recorder, sig)
    assert publisher.returncode == 0, publisher.stderr
    return code, err


def bag_info(folder):
    with open(folder / 'metadata.yaml') as handle:
        return yaml.safe_load(handle)['rosbag2_bagfile_information']


@pytest.mark.timeout(180)
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_every_message_of_a_burst_is_recorded_and_counted(tmp_path, ros_domain, sig):
    folder = tmp_path / 'bag'
    code, err = record_burst(folder, ros_domain.env(), sig)
    assert code == 0, err
    info = bag_info(folder)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    for topic in TOPICS:
        assert counts[topic] == BURST, topic
    assert counts[SHARED] == 2 * BURST
    assert HIDDEN not in counts
    completeness = json.loads(info['custom_data']['cfc_recorder_completeness'])
    assert HIDDEN not in completeness
    for topic in TOPICS:
        assert completeness[topic] == {'received': BURST, 'sent': BURST, 'completeness': 1.0}
    # The payloads in order, each once, the source time before the log time.
    with AnyReader([folder]) as reader:
        for topic in TOPICS:
            connections = [c for c in reader.connections if c.topic == topic]
            assert connections[0].msgtype == 'geometry_msgs/msg/PoseStamped'
            xs = [reader.deserialize(raw, c.msgtype).pose.position.x
                  for c, _, raw in reader.messages(connections=connections)]
            assert xs == [float(index) for index in range(BURST)]
    with open(folder / 'bag_0.mcap', 'rb') as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            if channel.topic in TOPICS:
                assert 0 < message.publish_time <= message.log_time


@pytest.mark.timeout(180)
def test_a_killed_recorder_leaves_a_bag_that_is_recovered(tmp_path, ros_domain):
    folder = tmp_path / 'bag'
    # Killed over a flush period after the burst: everything is in the file.
    record_burst(folder, ros_domain.env(), signal.SIGKILL, settle=1.0)
    assert not (folder / 'metadata.yaml').exists()
    assert os.listdir(folder) == ['bag_0.mcap']  # the chunk index file has no name
    info = recover_bag(str(folder))
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert all(counts[topic] == BURST for topic in TOPICS), counts


# -- in process: the loop with a private context ---------------------------------------

class Probe:
    """A private context, the recorder spun by its loop and a probe node by an executor."""

    def __init__(self, domain, folder, *ros_args):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain.domain_id)
        self.writer = BagWriter(str(folder))
        self.recorder = Recorder(self.writer, context=self.context, cli_args=[
            '--ros-args', *ros_args])
        self.loop = RecorderLoop(self.recorder)
        self.probe = rclpy.create_node('probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.probe)

    def spin_until(self, predicate, timeout=20.0):
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise TimeoutError('condition not reached in time')
            self.loop.spin_once(0.01)
            self.executor.spin_once(timeout_sec=0.001)

    def close(self):
        self.loop.destroy()
        self.executor.shutdown()
        self.recorder.destroy_node()
        self.probe.destroy_node()
        self.writer.close()
        rclpy.try_shutdown(context=self.context)


def records(folder, topic):
    with open(folder / f'{folder.name}_0.mcap', 'rb') as handle:
        return [message for _, channel, message in make_reader(handle).iter_messages()
                if channel.topic == topic]


def test_log_times_are_the_simulated_clock_and_each_clock_is_acknowledged(tmp_path,
                                                                          ros_domain):
    folder = tmp_path / 'sim'
    run = Probe(ros_domain, folder, '-p', 'use_sim_time:=true', '-p', 'lockstep:=true')
    try:
        clock = run.probe.create_publisher(Clock, '/clock', 10)
        poses = run.probe.create_publisher(PoseStamped, '/sim/pose', QoSProfile(depth=100))
        acks = []
        run.probe.create_subscription(StepAck, '/_lockstep/ack', acks.append, 100)
        run.spin_until(lambda: '/clock' in run.recorder.subscriptions_by_topic and
                       '/sim/pose' in run.recorder.subscriptions_by_topic)
        run.spin_until(lambda: run.recorder.subscriptions_by_topic['/clock']
                       .get_publisher_count() == 1 and clock.get_subscription_count() >= 2)
        for step in range(1, 6):
            stamp = Time(sec=100 + step)
            clock.publish(Clock(clock=stamp))
            run.spin_until(lambda: run.recorder.get_clock().now().nanoseconds ==
                           (100 + step) * 10**9)
            poses.publish(PoseStamped())
            run.spin_until(lambda: run.writer.topics['/sim/pose'].count == step)
        run.spin_until(lambda: len(acks) == 5)
    finally:
        run.close()
    assert [a.stamp.sec for a in acks] == [101, 102, 103, 104, 105]
    assert acks[0].node == '/cfc_recorder'
    assert [m.log_time for m in records(folder, '/sim/pose')] == [
        (100 + step) * 10**9 for step in range(1, 6)]
    assert [deserialize_message(m.data, Clock).clock.sec
            for m in records(folder, '/clock')] == [101, 102, 103, 104, 105]


def test_the_loop_answers_the_parameter_services(tmp_path, ros_domain):
    run = Probe(ros_domain, tmp_path / 'params', '-p', 'depth:=250')
    try:
        client = run.probe.create_client(GetParameters, '/cfc_recorder/get_parameters')
        run.spin_until(client.service_is_ready)
        future = client.call_async(GetParameters.Request(names=['depth', 'lockstep']))
        run.spin_until(future.done)
        # use_sim_time on and off: the time source adds, then destroys, a subscription
        # the loop must stop waiting on; the recording goes on.
        setter = run.probe.create_client(SetParameters, '/cfc_recorder/set_parameters')
        for value in (True, False):
            done = setter.call_async(SetParameters.Request(parameters=[
                Parameter('use_sim_time', value=value).to_parameter_msg()]))
            run.spin_until(done.done)
            assert done.result().results[0].successful
        poses = run.probe.create_publisher(PoseStamped, '/after', 10)
        run.spin_until(lambda: '/after' in run.recorder.subscriptions_by_topic and
                       poses.get_subscription_count() == 1)
        poses.publish(PoseStamped())
        run.spin_until(lambda: run.writer.topics['/after'].count == 1)
    finally:
        run.close()
    values = future.result().values
    assert values[0].integer_value == 250 and values[1].bool_value is False


@contextmanager
def recording(folder, domain, make_publishers):
    """Yield (publishers, writer, recorder, loop): the publishers exist before it looks."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain.domain_id)
    probe = rclpy.create_node('probe', context=context)
    publishers = make_publishers(probe)
    writer = BagWriter(str(folder))
    recorder = Recorder(writer, context=context)
    loop = RecorderLoop(recorder)
    try:
        yield publishers, writer, recorder, loop
    finally:
        loop.destroy()
        recorder.destroy_node()
        probe.destroy_node()
        writer.close()
        rclpy.try_shutdown(context=context)


def spin_until_subscribed(loop, publishers, end):
    while not all(p.get_subscription_count() for p in publishers):
        assert time.monotonic() < end, 'the recorder never subscribed'
        loop.spin_once(0.01)


def test_a_topic_of_two_publishers_is_left_out_of_the_completeness(tmp_path, ros_domain):
    # Both publishers exist before the recorder looks: it sees the topic with two.
    def publishers(probe):
        return ([probe.create_publisher(PoseStamped, '/two', 100) for _ in range(2)]
                + [probe.create_publisher(PoseStamped, '/one', 100)])
    with recording(tmp_path / 'two', ros_domain, publishers) as (
            (*shared, single), writer, recorder, loop):
        end = time.monotonic() + 20
        spin_until_subscribed(loop, [single, shared[0]], end)
        for _ in range(3):
            for publisher in shared + [single]:
                publisher.publish(PoseStamped())
        while writer.topics['/one'].count < 3 or writer.topics['/two'].count < 6:
            assert time.monotonic() < end, 'not every message arrived'
            loop.spin_once(0.01)
        completeness = recorder.completeness()
    assert '/two' in recorder.multi_publisher and '/one' not in recorder.multi_publisher
    assert completeness['/one'] == {'received': 3, 'sent': 3, 'completeness': 1.0}
    assert '/two' not in completeness


def test_at_a_stop_the_loop_records_every_message_waiting_in_its_histories(
        tmp_path, ros_domain):
    # A lagging recorder stopped last still holds the last steps of the nodes stopped
    # before it: drain() takes them all (500 of a depth of 1000), none lost.
    def publishers(probe):
        return [probe.create_publisher(PoseStamped, '/one', 1000)]
    with recording(tmp_path / 'drain', ros_domain, publishers) as (
            (publisher,), writer, _, loop):
        spin_until_subscribed(loop, [publisher], time.monotonic() + 20)
        for k in range(500):
            message = PoseStamped()
            message.pose.position.x = float(k)
            publisher.publish(message)
        time.sleep(0.5)  # delivered to the history (shared memory), not taken: no spin
        assert writer.topics['/one'].count == 0
        loop.drain()
        assert writer.topics['/one'].count == 500


# -- the writer's memory ---------------------------------------------------------------

def test_many_flushes_do_not_grow_the_writers_memory(tmp_path):
    """
    Each flush writes a chunk; mcap's Writer kept an index entry per chunk in memory.

    20 channels, a flush after every write: the memory the writer holds after 1200 more
    chunks is what it held after 200, within a few KiB (an index entry per chunk in
    memory was about 2.5 KiB each: 3 MiB).
    """
    folder = tmp_path / 'flushes'
    writer = BagWriter(str(folder), flush_period=0.0)
    qos = [qos_to_dict(QoSProfile(depth=10))]
    topics = [writer.add_topic(f'/t{index}', 'geometry_msgs/msg/PoseStamped', qos,
                               type_hash('geometry_msgs/msg/PoseStamped'))
              for index in range(20)]
    data = serialize_message(PoseStamped())

    def write_chunks(count, start):
        for step in range(start, start + count):
            writer.write_batch([(topic, data) for topic in topics], step, step)

    tracemalloc.start()
    try:
        write_chunks(200, 0)
        before = tracemalloc.get_traced_memory()[0]
        write_chunks(1200, 200)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    writer.close()
    assert after - before < 64 * 1024, f'{(after - before) / 1024:.0f} KiB more'
    # The summary still indexes every chunk: indexed readers find every message.
    with open(folder / 'flushes_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count == 1400
        assert sum(1 for _ in reader.iter_messages(topics=['/t7'])) == 1400
    with AnyReader([folder]) as reader:
        connections = [c for c in reader.connections if c.topic == '/t19']
        times = [t for _, t, _ in reader.messages(connections=connections)]
    assert times == list(range(1400))


def test_records_of_one_topic_written_in_one_go(tmp_path):
    folder = tmp_path / 'records'
    writer = BagWriter(str(folder))
    qos = [qos_to_dict(QoSProfile(depth=10))]
    a, b = (writer.add_topic(name, 'geometry_msgs/msg/PoseStamped', qos,
                             type_hash('geometry_msgs/msg/PoseStamped')) for name in ('/a', '/b'))
    payloads = []
    for x in range(7):
        message = PoseStamped()
        message.pose.position.x = float(x)
        payloads.append(serialize_message(message))
    writer.write_records(a, [(1000 + i, 900 + i, payloads[i]) for i in range(3)])
    writer.write(b, payloads[6], 1500, 1400)
    writer.write_records(a, [(2000 + i, 1900 + i, payloads[3 + i]) for i in range(3)])
    writer.write_records(b, [])
    writer.close()
    info = bag_info(folder)
    assert info['message_count'] == 7
    assert info['starting_time']['nanoseconds_since_epoch'] == 1000
    assert info['duration']['nanoseconds'] == 1002
    with open(folder / 'records_0.mcap', 'rb') as handle:
        messages = [(c.topic, m.sequence, m.log_time, m.publish_time,
                     deserialize_message(m.data, PoseStamped).pose.position.x)
                    for _, c, m in make_reader(handle).iter_messages(log_time_order=False)]
    assert messages == [('/a', 0, 1000, 900, 0.0), ('/a', 1, 1001, 901, 1.0),
                        ('/a', 2, 1002, 902, 2.0), ('/b', 0, 1500, 1400, 6.0),
                        ('/a', 3, 2000, 1900, 3.0), ('/a', 4, 2001, 1901, 4.0),
                        ('/a', 5, 2002, 1902, 5.0)]
