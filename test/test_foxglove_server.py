"""
The Foxglove WebSocket server, in process, seen by real ``websockets`` clients.

The protocol's messages (`cfc_bringup.foxglove_server`), and the law of a slow client's
queue.

Every message a client is given is sent, dropped (its queue full, oldest first) or left
unsent when it goes: queued = sent + dropped + unsent, exactly, and what it received is
what was sent, in order, the newest included. `send` never waits for a client.
"""

import json
import socket
import struct
import threading
import time

from cfc_bringup.foxglove_server import (FoxgloveServer, KEPT, MESSAGE_DATA, ServerError,
                                         STATUS_ERROR, STATUS_WARNING)
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

SCHEMA = 'float64 x\n'


class Logged(list):
    def __call__(self, level, text):
        self.append((level, text))


@pytest.fixture
def server():
    logged = Logged()
    made = FoxgloveServer('127.0.0.1', 0, 'test', log=logged)
    made.logged = logged
    yield made
    made.close()


def client(server, protocol='foxglove.sdk.v1', **options):
    return connect(f'ws://127.0.0.1:{server.port}', subprotocols=[protocol],
                   max_size=None, open_timeout=30, **options)


def channel(server, topic, latched=False):
    return server.add_channel(topic, 'cdr', 'test_msgs/msg/X', SCHEMA, 'ros2msg',
                              latched=latched)


def payload(index, size=8):
    return struct.pack('<Q', index) + bytes(size - 8)


def receive(connection, timeout=30):
    """Return the next frame: a dict (JSON) or (subscription, log time, payload)."""
    frame = connection.recv(timeout=timeout)
    if isinstance(frame, str):
        return json.loads(frame)
    assert frame[0] == MESSAGE_DATA
    subscription, log_time = struct.unpack_from('<IQ', frame, 1)
    return subscription, log_time, frame[13:]


def receive_until(connection, wanted):
    """Receive frames until one for which ``wanted`` is true; return the others too."""
    others = []
    while True:
        frame = receive(connection)
        if wanted(frame):
            return frame, others
        others.append(frame)


def is_op(op):
    return lambda frame: isinstance(frame, dict) and frame['op'] == op


@pytest.mark.parametrize('protocol', ['foxglove.sdk.v1', 'foxglove.websocket.v1'])
def test_either_name_of_the_protocol_is_taken_and_the_server_is_told_first(server, protocol):
    with client(server, protocol) as connection:
        assert connection.subprotocol == protocol
        info = receive(connection)
        assert info['op'] == 'serverInfo' and info['name'] == 'test'
        assert info['capabilities'] == [] and info['sessionId']


def test_a_client_is_told_the_channels_and_gets_what_it_subscribed(server):
    first = channel(server, '/a')
    with client(server) as connection:
        receive(connection)
        advertised = receive(connection)
        assert advertised == {'op': 'advertise', 'channels': [{
            'id': first, 'topic': '/a', 'encoding': 'cdr', 'schemaName': 'test_msgs/msg/X',
            'schema': SCHEMA, 'schemaEncoding': 'ros2msg'}]}
        # A channel added while the client is connected is advertised to it.
        second = channel(server, '/b')
        later, _ = receive_until(connection, is_op('advertise'))
        assert [c['topic'] for c in later['channels']] == ['/b']
        connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 7, 'channelId': second}]}))
        # Subscribed once the server answers a later request (a bad one: a status).
        connection.send(json.dumps({'op': 'ping'}))
        receive_until(connection, is_op('status'))
        server.send([(first, 1, payload(1)), (second, 2, payload(2)),
                     (second, 3, payload(3))])
        assert receive(connection) == (7, 2, payload(2))
        assert receive(connection) == (7, 3, payload(3))
        connection.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [7]}))
        connection.send(json.dumps({'op': 'ping'}))
        receive_until(connection, is_op('status'))
        server.send([(second, 4, payload(4))])
        connection.send(json.dumps({'op': 'ping'}))
        _, between = receive_until(connection, is_op('status'))
        assert between == []  # nothing of the channel it left
    wait_for(lambda: server.finished)
    # It was given the two messages of its subscription and took them, and it left while
    # the server went on: a WARN with its figures.
    assert [(c.queued, c.sent, c.dropped, c.unsent) for c in server.clients] == [(2, 2, 0, 0)]
    name = server.clients[0].name
    assert ('WARN', f'client {name} left mid-stream: 2 of its 2 messages sent, 0 dropped, '
            '0 unsent') in server.logged


def test_a_client_without_the_protocol_is_refused_at_the_handshake(server):
    with pytest.raises(InvalidStatus):
        connect(f'ws://127.0.0.1:{server.port}', subprotocols=['something.else'],
                open_timeout=30)


def test_a_slow_client_loses_its_oldest_and_every_message_is_accounted_for(server):
    total, size = 20_000, 1000
    data = channel(server, '/data')
    # The slow one takes nothing until every message has been given to the server (its
    # websockets reads one frame ahead, the kernel's buffers hold some more), then all.
    with client(server) as fast, client(server, max_queue=1) as slow:
        for connection, subscription in ((fast, 1), (slow, 2)):
            receive_until(connection, is_op('advertise'))
            connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': subscription, 'channelId': data}]}))
            connection.send(json.dumps({'op': 'ping'}))  # answered after the subscription
            receive_until(connection, is_op('status'))
        received = {fast: [], slow: []}
        reader = threading.Thread(target=read_all, args=(fast, received[fast]))
        reader.start()
        for start in range(0, total, 100):  # as a run's steps: batches, never a wait
            server.send([(data, index, payload(index, size)) for index in
                         range(start, start + 100)])
        names = {connection: '127.0.0.1:%d' % connection.socket.getsockname()[1]
                 for connection in (fast, slow)}
        figures = {connection: next(c for c in server.clients if c.name == name)
                   for connection, name in names.items()}
        assert figures[slow].queued == total  # given every message, and none waited for it
        assert figures[slow].dropped > 0
        # Now it reads: until its queue is empty and it holds every frame sent to it.
        counts = figures[slow]
        deadline = time.monotonic() + 60
        while True:
            try:
                received[slow].append(receive(slow, timeout=0.5))
            except TimeoutError:
                frames = sum(not isinstance(frame, dict) for frame in received[slow])
                if counts.queued == counts.sent + counts.dropped and frames == counts.sent:
                    break
                assert time.monotonic() < deadline, counts
        server.close()  # the fast one has its queue's rest before it is closed
        reader.join(60)
    closed = [text for level, text in server.logged if ' closed: ' in text]
    assert len(closed) == 2, server.logged  # both were there until the server closed
    for connection in (fast, slow):
        counts = figures[connection]
        print(counts)
        frames = [frame for frame in received[connection] if not isinstance(frame, dict)]
        indices = [frame[1] for frame in frames]
        assert counts.queued == total
        assert counts.queued == counts.sent + counts.dropped + counts.unsent, counts
        assert len(indices) == counts.sent, counts
        assert indices == sorted(set(indices))  # in order, none twice
        for _, log_time, data in frames:
            assert data == payload(log_time, size)
    slow_counts = figures[slow]
    if slow_counts.unsent == 0:  # the oldest are dropped: the newest of all reached it
        assert indices[-1] == total - 1
    told = [frame for frame in received[slow]
            if isinstance(frame, dict) and frame.get('id') == 'cfc.dropped']
    assert told and all(status['level'] == STATUS_WARNING for status in told)
    counts = [int(status['message'].split()[0]) for status in told]
    assert counts == sorted(counts) and counts[-1] <= slow_counts.dropped
    warnings = [text for level, text in server.logged if level == 'WARN']
    assert any('reads slower than the messages come' in text for text in warnings)
    assert any(f'{slow_counts.dropped} dropped' in text for text in warnings), warnings


def wait_for(condition, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.01)


def read_all(connection, frames):
    """Receive until the server closes the connection."""
    while True:
        try:
            frames.append(receive(connection, timeout=60))
        except ConnectionClosed:
            return


def test_a_latched_channel_gives_a_late_subscriber_its_last_messages_first(server):
    latched = channel(server, '/tf_static', latched=True)
    plain = channel(server, '/odom')
    server.send([(latched, index, payload(index)) for index in range(KEPT + 5)]
                + [(plain, 1, payload(1))])
    with client(server) as connection:
        receive_until(connection, is_op('advertise'))
        connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 1, 'channelId': latched}, {'id': 2, 'channelId': plain}]}))
        kept = [receive(connection) for _ in range(KEPT)]
        assert [frame[1] for frame in kept] == list(range(5, KEPT + 5))
        server.send([(plain, 2, payload(2))])
        assert receive(connection) == (2, 2, payload(2))  # nothing of /odom's past


@pytest.mark.parametrize('sent, problem', [
    ('this is not json', 'not JSON'),
    (b'\x07garbage', 'binary message'),
    ('[1, 2]', 'does not take: None'),
    ('{"op": "getParameters", "parameterNames": []}', "'getParameters'"),
    ('{"op": "subscribe", "subscriptions": 3}', 'without a list'),
    ('{"op": "subscribe", "subscriptions": [{"id": -1, "channelId": 1}]}', 'malformed'),
    ('{"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99}]}',
     'unknown channel 99'),
    ('{"op": "unsubscribe", "subscriptionIds": [5]}', 'no subscription: 5')])
def test_a_bad_message_is_answered_and_logged_and_the_client_is_served_on(server, sent,
                                                                          problem):
    data = channel(server, '/data')
    with client(server) as connection:
        receive_until(connection, is_op('advertise'))
        connection.send(sent)
        status, _ = receive_until(connection, is_op('status'))
        assert status['level'] == STATUS_ERROR and problem in status['message'], status
        connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 3, 'channelId': data}]}))
        connection.send(json.dumps({'op': 'ping'}))
        receive_until(connection, is_op('status'))
        server.send([(data, 5, payload(5))])
        assert receive(connection) == (3, 5, payload(5))
    assert [level for level, text in server.logged if problem in text] == ['WARN']


def test_a_clients_bad_messages_are_logged_up_to_a_bound(server):
    with client(server) as connection:
        receive(connection)
        for _ in range(20):
            connection.send('garbage')
        for _ in range(20):
            receive_until(connection, is_op('status'))
    bad = [text for level, text in server.logged if 'not JSON' in text]
    assert len(bad) == 5 and 'not logged' in bad[-1]


def test_a_duplicate_subscription_id_is_refused(server):
    first, second = channel(server, '/a'), channel(server, '/b')
    with client(server) as connection:
        receive_until(connection, is_op('advertise'))
        connection.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 1, 'channelId': first}, {'id': 1, 'channelId': second}]}))
        status, _ = receive_until(connection, is_op('status'))
        assert 'subscription id 1 already in use' in status['message']
        server.send([(second, 1, payload(1)), (first, 2, payload(2))])
        assert receive(connection) == (1, 2, payload(2))


def test_a_taken_port_is_one_line():
    with socket.socket() as holder:
        holder.bind(('127.0.0.1', 0))
        holder.listen()
        port = holder.getsockname()[1]
        with pytest.raises(ServerError, match=rf'^cannot serve on 127.0.0.1:{port} \(.+\)$'):
            FoxgloveServer('127.0.0.1', port, 'test')


def test_a_fault_in_a_clients_handling_is_a_warn_and_the_others_are_served_on(
        server, monkeypatch):
    data = channel(server, '/data')

    def fault(client, message):
        raise RuntimeError('a fault of ours')

    with client(server) as healthy:
        receive_until(healthy, is_op('advertise'))
        healthy.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 1, 'channelId': data}]}))
        healthy.send(json.dumps({'op': 'ping'}))
        receive_until(healthy, is_op('status'))
        monkeypatch.setattr(server, '_on_message', fault)
        with client(server) as faulty:
            receive(faulty)
            faulty.send('anything')
            with pytest.raises(ConnectionClosed):
                while True:
                    receive(faulty)
        server.send([(data, 9, payload(9))])
        assert receive(healthy) == (1, 9, payload(9))
    assert ('WARN', "a client's connection failed: RuntimeError('a fault of ours')") \
        in server.logged
