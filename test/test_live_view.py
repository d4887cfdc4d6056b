"""
The live view for Foxglove (`cfc_bringup.live_view`), seen by a real client of its protocol.

A small ``websockets`` client speaks the Foxglove WebSocket protocol (``foxglove.sdk.v1``,
the name the Foxglove app gives it) to a run started by ``scripts/cfc-run --foxglove
PORT``: it receives ``serverInfo`` and the channels' advertisements with their
``ros2msg`` schemas, subscribes, and decodes what it receives with rosbags' CDR reader
(no code of ours, no rclpy), from the advertised schema text. Every message received is
the bag's, byte for byte, at the bag's log time. Clients that send garbage or go away
mid-stream do not stop the run, and one that reads nothing until the run has ended loses
messages, counted in the run's report, rather than slowing it.
"""

import asyncio
import json
import os
import re
import socket
import struct
import subprocess
import threading
import time

from cfc_bringup.run_main import main
from helpers.cli import call_main
from mcap.reader import make_reader
import pytest
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from test_system import experiment_file, RUN
import websockets

PROTOCOL = 'foxglove.sdk.v1'  # the Foxglove app's name of the Foxglove WebSocket protocol
MESSAGE_DATA = 0x01  # a binary frame: opcode, subscription id (u32), log time (u64), payload
WATCHED = ('/leader/odom', '/f1/odom', '/formation/energy', '/tf_static')


def free_port():
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def bag_messages(bag):
    """Return {(topic, log time): [data]} and {topic: (schema name, schema text)} of a bag."""
    path = next(os.path.join(bag, name) for name in os.listdir(bag) if name.endswith('.mcap'))
    messages, schemas = {}, {}
    with open(path, 'rb') as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            messages.setdefault((channel.topic, message.log_time), []).append(message.data)
            schemas[channel.topic] = (schema.name, schema.data.decode())
    return messages, schemas


async def watch(url, topics, received, advertised, done):
    """Be a Foxglove client of ``url`` until the server goes: subscribe to ``topics``."""
    for _ in range(200):  # the server comes up with the run's process
        try:
            connection = await websockets.connect(url, subprotocols=[PROTOCOL],
                                                  max_size=None)
            break
        except OSError:
            await asyncio.sleep(0.1)
    else:
        raise AssertionError(f'no server at {url}')
    by_subscription = {}
    async with connection:
        assert connection.subprotocol == PROTOCOL
        try:
            async for frame in connection:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    received.setdefault('ops', []).append(message['op'])
                    if message['op'] == 'advertise':
                        wanted = []
                        for channel in message['channels']:
                            advertised[channel['topic']] = channel
                            if channel['topic'] in topics:
                                by_subscription[channel['id']] = channel['topic']
                                wanted.append({'id': channel['id'],
                                               'channelId': channel['id']})
                        if wanted:
                            await connection.send(json.dumps({'op': 'subscribe',
                                                              'subscriptions': wanted}))
                    elif message['op'] == 'status':
                        received.setdefault('status', []).append(message['message'])
                elif frame[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                    received.setdefault('data', []).append(
                        (by_subscription[subscription], log_time, bytes(frame[13:])))
        except websockets.ConnectionClosed:
            pass
    done.set()


async def unruly(url):
    """Connect, send garbage, subscribe to a channel that is not there, and leave."""
    for _ in range(200):
        try:
            async with websockets.connect(url, subprotocols=[PROTOCOL]) as connection:
                await connection.recv()
                await connection.send('this is not json')
                await connection.send(b'\x07garbage')
                await connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': 9, 'channelId': 123456}]}))
                await connection.recv()
            return True
        except OSError:
            await asyncio.sleep(0.1)
    return False


def sluggard(url, result, pause=4.0):
    """
    Be a client that subscribes to every channel and then reads nothing for ``pause`` s.

    It then reads everything until the server goes; ``result`` gets its port, the data
    frames it received and the status messages.
    """
    import websockets.sync.client
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16384)  # the kernel holds little
    for _ in range(200):
        try:
            sock.connect(('127.0.0.1', int(url.rsplit(':', 1)[1])))
            break
        except OSError:
            time.sleep(0.1)
    result['port'] = sock.getsockname()[1]
    frames, statuses = result.setdefault('frames', []), result.setdefault('status', [])
    with websockets.sync.client.connect(url, sock=sock, subprotocols=[PROTOCOL],
                                        max_size=None) as connection:
        reading_until = None
        while True:
            timeout = None if reading_until is None else reading_until - time.monotonic()
            try:
                frame = connection.recv(timeout=max(timeout, 0.0) if timeout is not None
                                        else 60)
            except TimeoutError:
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message['op'] == 'advertise':
                    connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                        {'id': c['id'], 'channelId': c['id']} for c in message['channels']]}))
            elif reading_until is None:  # the first data: read on a little, then stop
                reading_until = time.monotonic() + 0.5
        time.sleep(pause)
        try:
            for frame in connection:
                if isinstance(frame, str):
                    statuses.append(json.loads(frame))
                else:
                    frames.append(frame)
        except websockets.ConnectionClosed:
            pass


def client(url, topics=WATCHED):
    """Start a watching client in a thread; return (received, advertised, done, thread)."""
    received, advertised, done = {}, {}, threading.Event()
    thread = threading.Thread(target=lambda: asyncio.run(
        watch(url, topics, received, advertised, done)), daemon=True)
    thread.start()
    return received, advertised, done, thread


def check_received(received, advertised, bag):
    """Check what a client received against the bag; return how many messages it got."""
    messages, schemas = bag_messages(bag)
    assert received['ops'][0] == 'serverInfo'
    for topic in WATCHED:
        channel = advertised[topic]
        assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
        assert (channel['schemaName'], channel['schema']) == schemas[topic], topic
    data = received['data']
    topics = {topic for topic, _, _ in data}
    assert topics == set(WATCHED), (topics, received.get('status'))
    for topic, log_time, payload in data:
        assert payload in messages[(topic, log_time)], (topic, log_time)
    # The frames' root for the 3D panel: each vehicle's map -> odom.
    assert static_frames(received, schemas) == {'leader/odom', 'f1/odom', 'f2/odom'}
    topic = '/leader/odom'
    odometry = [(t, p) for name, t, p in data if name == topic]
    name, text = schemas[topic]
    store = get_typestore(Stores.EMPTY)
    store.register(types_of(name, text))
    first = store.deserialize_cdr(odometry[0][1], name)
    last = store.deserialize_cdr(odometry[-1][1], name)
    assert first.child_frame_id == topic.split('/')[1] + '/base_link'
    assert last.pose.pose.position.x > first.pose.pose.position.x  # it drove
    return len(data)


def static_frames(received, schemas):
    """Return the child frames of the /tf_static messages a client received (from map)."""
    name, text = schemas['/tf_static']
    store = get_typestore(Stores.EMPTY)
    store.register(types_of(name, text))
    frames = set()
    for topic, _, payload in received.get('data', ()):
        if topic == '/tf_static':
            for transform in store.deserialize_cdr(payload, name).transforms:
                assert transform.header.frame_id == 'map'
                frames.add(transform.child_frame_id)
    return frames


def types_of(name, text):
    """Return rosbags' types of a ros2msg schema: the message and each it embeds."""
    parts = re.split(r'^=+\nMSG: (\S+)\n', text, flags=re.M)
    types = get_types_from_msg(parts[0], name)
    for embedded, body in zip(parts[1::2], parts[2::2]):
        types.update(get_types_from_msg(body, embedded))
    return types


@pytest.mark.system
@pytest.mark.timeout(240)
def test_a_direct_run_streams_the_bags_messages_to_a_foxglove_client(tmp_path):
    port = free_port()
    url = f'ws://127.0.0.1:{port}'
    path = experiment_file(tmp_path, time_limit=6.0, engine='direct', diagnostics_rate=10)
    received, advertised, done, thread = client(url)
    slow = {}
    slow_thread = threading.Thread(target=sluggard, args=(url, slow), daemon=True)
    slow_thread.start()
    unruly_done = []
    garbage = threading.Thread(target=lambda: unruly_done.append(asyncio.run(unruly(url))),
                               daemon=True)
    garbage.start()
    run = subprocess.Popen([*RUN, path, '--no-progress', '--foxglove', str(port),
                            '--foxglove-pace', 'real'], stderr=subprocess.PIPE, text=True)
    # A second client comes once the run is 1 s in, long after /tf_static went out.
    deadline = time.monotonic() + 120
    while not any(log_time >= 1_000_000_000 for _, log_time, _ in received.get('data', ())):
        assert run.poll() is None and time.monotonic() < deadline, 'no data 1 s into the run'
        time.sleep(0.05)
    late, late_advertised, late_done, late_thread = client(url, ('/tf_static',))
    _, stderr = run.communicate(timeout=180)
    assert run.returncode == 0, stderr
    assert f'live view for Foxglove at {url}' in stderr
    for event, worker in ((done, thread), (late_done, late_thread)):
        event.wait(30)
        worker.join(30)
    slow_thread.join(60)
    garbage.join(30)
    assert unruly_done == [True]  # it sent its garbage and left while the run went on
    assert re.search(r'live view: WARN: client 127.0.0.1:\d+ sent a message that is not JSON',
                     stderr)
    assert re.search(r'live view: WARN: client 127.0.0.1:\d+ left mid-stream', stderr)
    bag = str(tmp_path / 'run' / 'bag')
    count = check_received(received, advertised, bag)
    # The latched map -> odom reached the late client too, as a transient-local topic
    # reaches a late subscriber.
    assert static_frames(late, bag_messages(bag)[1]) == {'leader/odom', 'f1/odom', 'f2/odom'}
    # Paced to the wall, the run lasts its 6 s; how much of it the client saw depends on
    # when it subscribed (a busy machine), so the figure is printed, not bounded.
    report = re.search(r'live view: (\d+) messages sent; (.*)', stderr)
    sent = int(report.group(1))
    print(f'the client received {count} messages of its three topics; {report.group(0)}')
    assert sent >= count
    # The client that read nothing for 4 s of the run lost messages, each counted: its
    # queue's oldest, dropped; what it was sent, it received (at most: the close may cut
    # the socket's last bytes); it was told of the drops, and the run went on.
    figures = re.search(rf'client 127.0.0.1:{slow["port"]}: (\d+) of (\d+) sent, (\d+) '
                        r'dropped, (\d+) unsent', report.group(2))
    assert figures, (slow.get('port'), report.group(0))
    to_it, queued, dropped, unsent = map(int, figures.groups())
    assert dropped > 0 and to_it + dropped + unsent == queued <= sent
    assert 0 < len(slow['frames']) <= to_it
    assert any(status.get('id') == 'cfc.dropped' for status in slow['status']), slow['status']
    assert re.search(rf'live view: WARN: client 127.0.0.1:{slow["port"]} reads slower', stderr)


@pytest.mark.system
@pytest.mark.timeout(240)
def test_a_run_over_dds_streams_from_the_recorder(tmp_path):
    port = free_port()
    url = f'ws://127.0.0.1:{port}'
    path = experiment_file(tmp_path, time_limit=6.0, clock='lockstep', layout='single')
    received, advertised, done, thread = client(url)
    run = subprocess.run([*RUN, path, '--no-progress', '--foxglove', str(port)],
                         capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr
    done.wait(30)
    thread.join(30)
    count = check_received(received, advertised, str(tmp_path / 'run' / 'bag'))
    print(f'the client received {count} messages; status messages: '
          f'{received.get("status", [])}')
    log = (tmp_path / 'run' / 'logs' / 'recorder.log').read_text()
    assert f'live view for Foxglove at {url}' in log


@pytest.mark.parametrize('port, message', [
    ('70000', r'foxglove: port must be an integer in \[1, 65535\], not 70000'),
    ('taken', r'foxglove: port \d+ on 127.0.0.1 is taken')])
def test_a_bad_or_taken_port_is_refused_before_anything_starts(tmp_path, port, message):
    path = experiment_file(tmp_path, time_limit=2.0, engine='direct')
    with socket.socket() as holder:
        holder.bind(('127.0.0.1', 0))
        holder.listen()
        if port == 'taken':
            port = str(holder.getsockname()[1])
        code, _, err = call_main(main, 'cfc-run', path, '--foxglove', port)
    assert code == 2
    assert re.fullmatch(f'cfc-run: {message}\n', err), err
    assert not (tmp_path / 'run').exists()


def test_an_experiments_foxglove_keys_are_checked(tmp_path):
    from cfc_bringup.experiment import load_experiment
    assert load_experiment(experiment_file(tmp_path, foxglove=True)).foxglove == 8765
    assert load_experiment(experiment_file(tmp_path)).foxglove is None
    with pytest.raises(ValueError, match=r'foxglove_pace must be one of sim, real'):
        load_experiment(experiment_file(tmp_path, foxglove=9000, foxglove_pace='fast'))
    with pytest.raises(ValueError, match=r'foxglove: port must be an integer'):
        load_experiment(experiment_file(tmp_path, foxglove='8765'))
