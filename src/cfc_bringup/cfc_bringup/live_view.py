"""
A live view of a run for Foxglove: every topic the bag records, served as it is written.

`FoxgloveView` is the bag writer's mirror (`cfc_bag.bag.BagWriter`): each topic the bag
registers is advertised on a Foxglove WebSocket server (``foxglove-sdk``; the Foxglove
WebSocket protocol, subprotocol ``foxglove.sdk.v1``) with the same ``ros2msg`` schema
the bag holds and ``cdr`` encoding, and each message goes out as the bag gets it, with
its log time. So the live
view is the bag's content, in both engines: in the recorder's process for a run over
DDS (on the host with the recorder, with ``--nodes``), in the run's own process for the
direct engine, which streams at the simulated pace or, with ``pace='real'``, waits so
that the simulated time never runs ahead of the wall's.

The run's latched topics (``/tf_static``, the leader's path, ``/obstacles``,
``/formation/transition``: published once or seldom, transient local; in lockstep the
data topics are transient local too, but a late viewer wants them live, not again) keep
their messages, as a transient-local writer keeps its history (at most `LATCHED_KEPT`),
and a client that subscribes to one later gets them with the next messages sent: the 3D
panel of a client that connects while a run goes still has map -> ``<v>/odom``. The SDK
sends to every subscriber of a channel, so those already subscribed get them again (the
same messages, with their log times).

A client too slow for the stream loses the oldest messages (the SDK keeps a backlog of
`BACKLOG` per client and drops the oldest data first), so the run is never slowed by a
viewer; the server is bound to ``host`` (default this machine only).

The port is checked before anything starts (`check_port`): out of range, or taken, one
line and exit 2.
"""

from collections import deque
import errno
import socket
import time

from cfc_common.topics import OBSTACLES_TOPIC, TF_STATIC_TOPIC, TRANSITION_TOPIC

DEFAULT_PORT = 8765
DEFAULT_HOST = '127.0.0.1'
BACKLOG = 1024  # messages queued per client before the oldest are dropped
LATCHED_KEPT = 100  # messages of a latched topic kept for clients that subscribe later
LATCHED_TOPICS = (TF_STATIC_TOPIC, OBSTACLES_TOPIC, TRANSITION_TOPIC)
PATH_TYPE = 'nav_msgs/msg/Path'  # the leader's path, latched
PACES = ('sim', 'real')


class LiveViewError(ValueError):
    """A live view that cannot start: one line."""


def check_port(port, host=DEFAULT_HOST, check_free=True):
    """
    Return ``port`` if it is in [1, 65535] and free on ``host``, else raise LiveViewError.

    With ``check_free`` False only the range is checked (an experiment file, read on a
    machine that may not be the one that runs it).
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise LiveViewError(f'foxglove: port must be an integer in [1, 65535], not {port!r}')
    if not check_free:
        return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as error:
            taken = error.errno == errno.EADDRINUSE
            raise LiveViewError(f'foxglove: port {port} on {host} '
                                f'{"is taken" if taken else f"cannot be used ({error.strerror})"}'
                                ) from None
    return port


class FoxgloveView:
    """
    A Foxglove WebSocket server showing a bag as it is written (the bag writer's mirror).

    Parameters
    ----------
    port : int
        The server's port.
    host : str
        The address it binds to.
    pace : str
        ``sim``: every message as soon as it is written; ``real``: a message is held
        until as much wall time has passed since the first as log time has.
    name : str
        The server's name, as clients show it.

    """

    def __init__(self, port=DEFAULT_PORT, host=DEFAULT_HOST, pace='sim', name='cfc'):
        import foxglove  # only a run that asks for a live view needs the SDK
        if pace not in PACES:
            raise LiveViewError(f'foxglove pace must be one of {", ".join(PACES)}, '
                                f'not {pace!r}')
        self._foxglove = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port,
                                                context=self.context,
                                                server_listener=_Subscriptions(self),
                                                message_backlog_size=BACKLOG)
        except Exception as error:  # noqa: B902 (the SDK's own error type)
            raise LiveViewError(f'foxglove: cannot serve on {host}:{port} ({error})') from None
        self.host, self.port, self.pace = host, self.server.port, pace
        self.channels = {}  # bag channel id -> foxglove Channel
        self.latched = {}  # bag channel id -> deque of (data, log time) of a latched topic
        self._by_sdk_id = {}  # the SDK's channel id -> bag channel id
        self.resend = set()  # bag channel ids of latched topics with a new subscriber
        self.sent = 0
        self._first = None  # (log time [ns], wall time [s]) of the first message

    @property
    def url(self):
        """Return the address a Foxglove client opens."""
        return f'ws://{self.host}:{self.port}'

    def add_topic(self, topic, schema):
        """Advertise a bag topic (`cfc_bag.bag.Topic`) with its ros2msg schema's bytes."""
        foxglove = self._foxglove
        channel = self.channels[topic.channel_id] = foxglove.Channel(
            topic.name, message_encoding='cdr', context=self.context,
            schema=foxglove.Schema(name=topic.type_name, encoding='ros2msg', data=schema))
        if topic.name in LATCHED_TOPICS or topic.type_name == PATH_TYPE:
            self.latched[topic.channel_id] = deque(maxlen=LATCHED_KEPT)
        self._by_sdk_id[channel.id()] = topic.channel_id

    def log(self, messages):
        """Send ``messages``: (channel id, sequence, log time [ns], publish time, data)."""
        if self.resend:
            self._resend()
        for channel_id, _, log_time, _, data in messages:
            channel = self.channels.get(channel_id)
            if channel is None:
                continue
            if self.pace == 'real':
                self._wait_for(log_time)
            data = data if isinstance(data, bytes) else bytes(data)
            kept = self.latched.get(channel_id)
            if kept is not None:
                kept.append((data, log_time))
            channel.log(data, log_time=log_time)
            self.sent += 1

    def subscribed(self, sdk_channel_id):
        """Note a client's subscription (the SDK's thread): a latched topic is sent again."""
        channel_id = self._by_sdk_id.get(sdk_channel_id)
        if channel_id in self.latched:
            self.resend.add(channel_id)

    def _resend(self):
        while self.resend:
            channel_id = self.resend.pop()
            channel = self.channels[channel_id]
            for data, log_time in list(self.latched[channel_id]):
                channel.log(data, log_time=log_time)
                self.sent += 1

    def _wait_for(self, log_time):
        now = time.monotonic()
        if self._first is None:
            self._first = (log_time, now)
            return
        due = self._first[1] + (log_time - self._first[0]) * 1e-9
        if due > now:
            time.sleep(due - now)

    def close(self):
        """Stop the server (its clients are disconnected)."""
        for channel in self.channels.values():
            channel.close()
        self.server.stop()


class _Subscriptions:
    """The server's listener (`foxglove.websocket.ServerListener`): new subscriptions."""

    def __init__(self, view):
        self.view = view

    def on_subscribe(self, client, channel):
        self.view.subscribed(channel.id)

    def on_unsubscribe(self, client, channel):
        pass
