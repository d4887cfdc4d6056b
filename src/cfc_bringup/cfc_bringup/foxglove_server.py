"""
A server of the Foxglove WebSocket protocol (v1) that never waits for a client.

The protocol (github.com/foxglove/ws-protocol, ``docs/spec.md``): the server sends
``serverInfo`` and ``advertise`` (JSON), a client answers ``subscribe`` and
``unsubscribe``, and each message goes to each subscriber as a binary ``messageData``
frame: opcode 0x01, the subscription's id (u32), the log time (u64, ns), the payload,
little-endian. Both names of the subprotocol are accepted: ``foxglove.sdk.v1`` (the
Foxglove app and foxglove-sdk) and ``foxglove.websocket.v1`` (the specification).

Each client has a queue of its own, bounded to ``backlog`` messages. `send` puts a
message into every subscriber's queue and returns at once; a task per client takes it
from there to the socket as fast as the client reads. A client slower than the stream
has its oldest queued messages dropped, and every drop counted: the client is told by a
``status`` warning (at most once per `DROP_STATUS_PERIOD`), the log by a WARN at the
first, and `clients` and `finished` hold each client's figures (queued = sent + dropped +
still queued). So the process that streams (a run) is never slowed by a viewer, and a
viewer never waits on another. Control messages (``advertise``, ``status``) are never
dropped. The kernel's send buffer of a client is bounded (`SEND_BUFFER`), so that what
waits for a slow client waits in its queue, where it is counted, and is fresh when sent.

A channel made ``latched`` keeps its last messages (as a transient-local writer keeps
its history) and a new subscription to it gets them first: a viewer that connects while
a run goes still has what was sent once at the start.

What a client sends that the protocol does not allow here (not JSON, a binary frame, an
unknown operation or channel) is answered with a ``status`` error and logged as a WARN
(the first `WARNINGS_LOGGED` of each client), and a client that leaves before the server
closes is logged as a WARN with its figures; the server goes on.

The server runs an asyncio loop (``websockets``) in a thread of its own. It holds no ROS
and no run: `cfc_bringup.live_view` puts a bag on it.
"""

import asyncio
from collections import deque
import json
import logging
import socket
import struct
import sys
import threading
import time

PROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
MESSAGE_DATA = 0x01
STATUS_INFO, STATUS_WARNING, STATUS_ERROR = 0, 1, 2
BACKLOG = 1024  # messages queued per client before the oldest are dropped
DROP_STATUS_PERIOD = 1.0  # [s] at most one status a client is sent about its drops
CLOSE_DRAIN = 2.0  # [s] at the close, the time the clients have to take their queues (and
# then to answer the close: a run ends at most twice this after its last message)
SEND_BUFFER = 256 * 1024  # [bytes] the kernel's part of a client's backlog (SO_SNDBUF)
WARNINGS_LOGGED = 5  # of each client's bad messages
KEPT = 100  # messages of a latched channel kept for later subscribers
BATCH, BATCH_BYTES = 256, 256 * 1024  # at most this many messages written at once
COALESCE = 0.01  # [s] a woken client's task waits this long for more before it writes
_HEAD = struct.Struct('<BIQ')
_U32_MAX = 2 ** 32 - 1


class ServerError(Exception):
    """The server cannot start (its address): one line."""


class ClientFigures:
    """What a client was sent: every count is of messages (data, not control)."""

    __slots__ = ('name', 'queued', 'sent', 'dropped', 'unsent')

    def __init__(self, name):
        self.name = name
        self.queued = 0  # put into its queue
        self.sent = 0  # written to its socket
        self.dropped = 0  # dropped from its full queue, oldest first
        self.unsent = 0  # still queued when it left or the server closed

    def __repr__(self):
        return (f'{self.name}: {self.queued} queued, {self.sent} sent, {self.dropped} '
                f'dropped, {self.unsent} unsent')


class _Client:
    """One connection: its queues (guarded by ``lock``), subscriptions and figures."""

    def __init__(self, connection, loop, backlog):
        host, port = connection.remote_address[:2]
        self.connection = connection
        self.figures = ClientFigures(f'{host}:{port}')
        self.lock = threading.Lock()
        self.control = deque()  # str frames, never dropped
        self.data = deque()  # bytes frames, at most backlog
        self.backlog = backlog
        self.subscriptions = {}  # subscription id -> channel id
        self.wake = asyncio.Event()
        self.waiting = False
        self.closed = False
        self.loop = loop
        self.told_at = -DROP_STATUS_PERIOD  # when it was last told of its drops
        self.warnings = 0

    @property
    def name(self):
        return self.figures.name

    def put(self, frame):
        """
        Queue a data frame (``lock`` held): the oldest goes if the queue is full.

        Return True at the client's first drop.
        """
        figures = self.figures
        figures.queued += 1
        if len(self.data) >= self.backlog:
            self.data.popleft()
            figures.dropped += 1
            now = time.monotonic()
            if now - self.told_at >= DROP_STATUS_PERIOD:
                self.told_at = now
                self.control.append(_status(
                    STATUS_WARNING, f'{figures.dropped} messages dropped: this client takes '
                    f'them slower than they come (at most {self.backlog} are kept for it)',
                    'cfc.dropped'))
            self.data.append(frame)
            return figures.dropped == 1
        self.data.append(frame)
        return False

    def wake_up(self):
        """After a put (``lock`` held): wake the client's task if it waits."""
        if self.waiting:
            self.waiting = False
            self.loop.call_soon_threadsafe(self.wake.set)

    def put_control(self, frame):
        """Queue a control frame (never dropped) and wake the client's task."""
        with self.lock:
            self.control.append(frame)
            self.wake_up()


def _message_data(subscription, log_time, data):
    """Return a ``messageData`` frame: opcode, subscription id, log time [ns], payload."""
    return _HEAD.pack(MESSAGE_DATA, subscription, log_time) + data


def _status(level, message, status_id=None):
    status = {'op': 'status', 'level': level, 'message': message}
    if status_id is not None:
        status['id'] = status_id
    return json.dumps(status)


class FoxgloveServer:
    """
    A Foxglove WebSocket server on ``host``:``port`` (0: any free port), started at once.

    Parameters
    ----------
    host, port : str, int
        Where it listens.
    name : str
        The server's name, as clients show it.
    backlog : int
        Messages queued per client before its oldest are dropped.
    log : callable or None
        ``log(level, text)`` with level ``'INFO'`` or ``'WARN'``: clients coming and going,
        drops and bad messages. Called from the server's thread and from `send`'s.

    Raises
    ------
    ServerError
        If it cannot listen there (a taken port, an address not of this machine).

    """

    def __init__(self, host, port, name, backlog=BACKLOG, log=None):
        self.name, self.backlog = name, backlog
        self._log = log if log is not None else (lambda level, text: None)
        self._lock = threading.Lock()  # channels, subscribers, clients; before a client's
        self._channels = {}  # channel id -> its advertisement
        self._kept = {}  # channel id -> deque of (log time, data) of a latched channel
        self._subscribers = {}  # channel id -> {client: subscription id}
        self._clients = []
        self.finished = []  # ClientFigures of the clients that have left
        self._session = str(time.time_ns())
        self._loop = asyncio.new_event_loop()
        self._server = None
        self._closed = False
        started = threading.Event()
        failure = []
        self._thread = threading.Thread(target=self._serve, args=(host, port, started, failure),
                                        name='foxglove-server', daemon=True)
        self._thread.start()
        started.wait()
        if failure:
            self._thread.join()
            raise ServerError(f'cannot serve on {host}:{port} ({failure[0]})')
        self.host = host
        self.port = self._server.sockets[0].getsockname()[1]

    # -- the streaming side (any thread) ---------------------------------------------

    def add_channel(self, topic, encoding, schema_name, schema, schema_encoding,
                    latched=False):
        """Advertise a channel to every client, now and later; return its id."""
        with self._lock:
            channel_id = len(self._channels) + 1
            channel = self._channels[channel_id] = {
                'id': channel_id, 'topic': topic, 'encoding': encoding,
                'schemaName': schema_name, 'schema': schema, 'schemaEncoding': schema_encoding}
            if latched:
                self._kept[channel_id] = deque(maxlen=KEPT)
            frame = json.dumps({'op': 'advertise', 'channels': [channel]})
            for client in self._clients:
                client.put_control(frame)
        return channel_id

    def send(self, messages):
        """
        Queue ``messages``, (channel id, log time [ns], data), for their subscribers.

        Never waits for a client: a full queue loses its oldest message instead.
        """
        woken, slow = set(), []
        with self._lock:
            kept, subscribers = self._kept, self._subscribers
            for channel_id, log_time, data in messages:
                latched = kept.get(channel_id)
                if latched is not None:
                    latched.append((log_time, data))
                for client, subscription in subscribers.get(channel_id, {}).items():
                    with client.lock:
                        if client.put(_message_data(subscription, log_time, data)):
                            slow.append(client)
                    woken.add(client)
            for client in woken:
                with client.lock:
                    client.wake_up()
        for client in slow:
            self._log('WARN', f'client {client.name} reads slower than the messages come: '
                      f'its oldest are dropped (at most {self.backlog} kept for it)')

    @property
    def clients(self):
        """Return the figures of every client, connected or gone (connected last)."""
        with self._lock:
            return self.finished + [client.figures for client in self._clients]

    def close(self):
        """Give the clients `CLOSE_DRAIN` s to take their queues, then disconnect them."""
        if self._closed:
            return
        self._closed = True
        try:
            asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(
                2 * CLOSE_DRAIN + 30)
        except Exception as error:  # noqa: B902 (a close must not fail the run's end)
            self._log('WARN', f'the server did not close cleanly ({error!r})')
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(30)

    # -- the server's thread ----------------------------------------------------------

    def _serve(self, host, port, started, failure):
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(self._listen(host, port))
        except (OSError, OverflowError) as error:  # taken, not here, out of range
            failure.append(getattr(error, 'strerror', None) or error)
        except Exception as error:  # noqa: B902 (said by the caller, in one line)
            failure.append(f'{type(error).__name__}: {error}')
        finally:
            started.set()
        if failure:
            self._loop.close()
            return
        try:
            self._loop.run_forever()
        finally:
            self._loop.close()

    async def _listen(self, host, port):
        from websockets.asyncio.server import serve
        return await serve(self._handle, host, port, subprotocols=list(PROTOCOLS),
                           compression=None, max_size=2 ** 20, close_timeout=CLOSE_DRAIN,
                           logger=_Logger(self._log))

    async def _shutdown(self):
        deadline = self._loop.time() + CLOSE_DRAIN
        while self._loop.time() < deadline and any(
                client.data or client.control for client in list(self._clients)):
            await asyncio.sleep(0.02)
        self._server.close()
        await self._server.wait_closed()

    async def _handle(self, connection):
        import websockets
        # The backlog is the client's queue, not the kernel's: left to itself, Linux lets
        # a socket's send buffer grow to megabytes, where old messages wait uncounted.
        sock = connection.transport.get_extra_info('socket')
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        client = _Client(connection, self._loop, self.backlog)
        with self._lock:
            self._clients.append(client)
            client.control.append(json.dumps({
                'op': 'serverInfo', 'name': self.name, 'capabilities': [],
                'supportedEncodings': [], 'metadata': {}, 'sessionId': self._session}))
            if self._channels:
                client.control.append(json.dumps({'op': 'advertise',
                                                  'channels': list(self._channels.values())}))
        self._log('INFO', f'client {client.name} connected')
        pump = asyncio.create_task(self._pump(client))
        try:
            async for message in connection:
                self._on_message(client, message)
        except websockets.ConnectionClosed:
            pass
        finally:
            with self._lock:
                self._clients.remove(client)
                for subscribers in self._subscribers.values():
                    subscribers.pop(client, None)
                with client.lock:
                    client.closed = True
            client.wake.set()  # this thread's: its task ends
            await pump
            figures = client.figures
            figures.unsent = len(client.data)
            client.data.clear()
            with self._lock:
                self.finished.append(figures)
            lost = figures.dropped + figures.unsent
            why = ' (it read slower than they came)' if figures.dropped else ''
            midstream = not self._closed  # it went while the stream goes on
            self._log('WARN' if lost or midstream else 'INFO',
                      f'client {client.name} {"left mid-stream" if midstream else "closed"}: '
                      f'{figures.sent} of its {figures.queued} messages sent, '
                      f'{figures.dropped} dropped{why}, {figures.unsent} unsent')

    async def _pump(self, client):
        """Write a client's queues to its socket, control first, until it goes."""
        import websockets
        from websockets.exceptions import InvalidState
        connection, figures = client.connection, client.figures
        while True:
            with client.lock:
                control = list(client.control)
                client.control.clear()
                data = []
                if client.closed:
                    if not control:
                        return
                else:
                    size = 0
                    while client.data and len(data) < BATCH and size < BATCH_BYTES:
                        data.append(client.data.popleft())
                        size += len(data[-1])
                if not control and not data:
                    client.waiting = True
                    client.wake.clear()
            if not control and not data:
                await client.wake.wait()
                # What comes in the next moment goes in the same write: a run hands its
                # messages over a few at a time, and each write costs a system call.
                await asyncio.sleep(COALESCE)
                continue
            try:
                _write(connection, control, data)
                await connection.drain()
            except (websockets.ConnectionClosed, InvalidState, OSError):
                with client.lock:
                    client.data.extendleft(reversed(data))  # not sent: counted as unsent
                    client.closed = True
                    client.control.clear()
                return
            figures.sent += len(data)

    def _on_message(self, client, message):
        if isinstance(message, bytes):
            return self._refuse(client, 'sent a binary message; this server takes none '
                                '(it has no clientPublish)')
        try:
            request = json.loads(message)
        except ValueError:
            return self._refuse(client, 'sent a message that is not JSON')
        op = request.get('op') if isinstance(request, dict) else None
        if op == 'subscribe':
            return self._subscribe(client, request.get('subscriptions'))
        if op == 'unsubscribe':
            return self._unsubscribe(client, request.get('subscriptionIds'))
        self._refuse(client, f'sent an operation this server does not take: {op!r}')

    def _subscribe(self, client, subscriptions):
        if not isinstance(subscriptions, list):
            return self._refuse(client, 'sent a subscribe without a list of subscriptions')
        for subscription in subscriptions:
            if not isinstance(subscription, dict) or not all(
                    _is_u32(subscription.get(key)) for key in ('id', 'channelId')):
                self._refuse(client, f'sent a malformed subscription: {subscription!r}')
                continue
            subscription_id, channel_id = subscription['id'], subscription['channelId']
            with self._lock:
                if channel_id not in self._channels:
                    problem = f'unknown channel {channel_id}'
                elif subscription_id in client.subscriptions:
                    problem = f'subscription id {subscription_id} already in use'
                else:
                    problem = None
                    client.subscriptions[subscription_id] = channel_id
                    self._subscribers.setdefault(channel_id, {})[client] = subscription_id
                    with client.lock:  # a latched channel's history first, in order
                        for log_time, data in self._kept.get(channel_id, ()):
                            client.put(_message_data(subscription_id, log_time, data))
                        client.wake_up()
            if problem:
                self._refuse(client, f'subscribed to {problem}')

    def _unsubscribe(self, client, subscription_ids):
        if not isinstance(subscription_ids, list):
            return self._refuse(client, 'sent an unsubscribe without a list of ids')
        for subscription_id in subscription_ids:
            with self._lock:
                channel_id = client.subscriptions.pop(subscription_id, None) \
                    if _is_u32(subscription_id) else None
                if channel_id is not None:
                    self._subscribers.get(channel_id, {}).pop(client, None)
            if channel_id is None:
                self._refuse(client, f'unsubscribed from no subscription: {subscription_id!r}')

    def _refuse(self, client, problem):
        client.put_control(_status(STATUS_ERROR, problem[0].upper() + problem[1:]))
        client.warnings += 1
        if client.warnings <= WARNINGS_LOGGED:
            more = ' (its further bad messages are not logged)' \
                if client.warnings == WARNINGS_LOGGED else ''
            self._log('WARN', f'client {client.name} {problem}{more}')


def _write(connection, control, data):
    """
    Frame ``control`` (text) and ``data`` (binary) messages and write them at once.

    ``websockets``' own ``send`` writes each frame with a system call of its own, which
    on this machine's loopback costs about 75 us a message (the receiver's wake-up is
    paid there): its sans-I/O protocol frames them here, and one write takes them all,
    as its ``send_data`` would but joined. Raises ``InvalidState`` if the connection is
    no longer open.
    """
    protocol = connection.protocol
    for message in control:
        protocol.send_text(message.encode())
    for message in data:
        protocol.send_binary(message)
    chunks = protocol.data_to_send()
    transport = connection.transport
    written = b''.join(chunks)
    if written:
        transport.write(written)
    if not all(chunks) and transport.can_write_eof():  # b'': the protocol's half-close
        transport.write_eof()


def _is_u32(value):
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= _U32_MAX


class _Logger:
    """
    websockets' logger: a failed handler (a fault of ours) is a WARN, the rest unsaid.

    Its handshake failures (a port scan, a client without the protocol) and its debug
    lines are not the run's business. (websockets logs through a ``LoggerAdapter``,
    which asks `isEnabledFor` and then calls `log`.)
    """

    def __init__(self, log):
        self._log = log

    def isEnabledFor(self, level):  # noqa: N802 (logging's name)
        return level >= logging.ERROR

    def log(self, level, message, *args, **kwargs):
        if level >= logging.ERROR and str(message).startswith('connection handler failed'):
            self._log('WARN', f"a client's connection failed: {sys.exc_info()[1]!r}")

    def error(self, message, *args, **kwargs):
        self.log(logging.ERROR, message, *args, **kwargs)

    exception = error

    def __getattr__(self, name):
        return lambda *args, **kwargs: None
