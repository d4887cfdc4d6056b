"""
A live view of a run for Foxglove: every topic the bag records, served as it is written.

`FoxgloveView` is the bag writer's mirror (`cfc_bag.bag.BagWriter`): each topic the bag
registers is advertised on a Foxglove WebSocket server (`cfc_bringup.foxglove_server`;
the Foxglove WebSocket protocol v1, subprotocol ``foxglove.sdk.v1`` or
``foxglove.websocket.v1``) with the same ``ros2msg`` schema the bag holds and ``cdr``
encoding, and each message goes out as the bag gets it, with its log time. So the live
view is the bag's content, in both engines: in the recorder's process for a run over
DDS (on the host with the recorder, with ``--nodes``), in the run's own process for the
direct engine, which streams at the simulated pace or, with ``pace='real'``, waits so
that the simulated time never runs ahead of the wall's.

The run's latched topics (``/tf_static``, the leader's path, ``/obstacles``,
``/formation/transition``: published once or seldom, transient local; in lockstep the
data topics are transient local too, but a late viewer wants them live, not again) keep
their last messages, as a transient-local writer keeps its history (at most
`foxglove_server.KEPT`), and a client that subscribes to one later gets them first: the
3D panel of a client that connects while a run goes still has map -> ``<v>/odom``.

A client too slow for the stream loses its oldest messages (each client has a queue of
its own, of `foxglove_server.BACKLOG` messages), so the run is never slowed by a viewer:
the drops are counted, the client is told by a status warning, the run's log gets a WARN
and, at the end, each client's figures (`report`). The server is bound to ``host``
(default this machine only).

The port is checked before anything starts (`check_port`): out of range, or taken, one
line and exit 2.
"""

import errno
import socket
import sys
import time
from urllib.parse import quote

from cfc_common.topics import OBSTACLES_TOPIC, TF_STATIC_TOPIC, TRANSITION_TOPIC


DEFAULT_PORT = 8765
DEFAULT_HOST = '127.0.0.1'
APP = 'https://app.foxglove.dev'  # the Foxglove app, which opens a server's address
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
    log : callable
        ``log(text)``: clients coming and going, slow clients' drops, bad messages (a
        WARN is marked so in the text). Default: standard error.

    """

    def __init__(self, port=DEFAULT_PORT, host=DEFAULT_HOST, pace='sim', name='cfc',
                 log=None):
        if pace not in PACES:
            raise LiveViewError(f'foxglove pace must be one of {", ".join(PACES)}, '
                                f'not {pace!r}')
        say = log or (lambda text: print(text, file=sys.stderr, flush=True))
        # (asyncio and the server only when there is a view: a run's start pays 25 ms less)
        from .foxglove_server import FoxgloveServer, ServerError
        try:
            self.server = FoxgloveServer(
                host, port, name,
                log=lambda level, text: say(f'live view: {"WARN: " if level == "WARN" else ""}'
                                            f'{text}'))
        except ServerError as error:
            raise LiveViewError(f'foxglove: {error}') from None
        self.host, self.port, self.pace = host, self.server.port, pace
        self.channels = {}  # bag channel id -> the server's channel id
        self.sent = 0  # messages streamed (to every subscriber they had)
        self._first = None  # (log time [ns], wall time [s]) of the first message

    @property
    def url(self):
        """Return the address a Foxglove client opens."""
        return f'ws://{self.host}:{self.port}'

    @property
    def app_url(self):
        """Return the Foxglove app's address that opens this server."""
        return f'{APP}?ds=foxglove-websocket&ds.url={quote(self.url, safe="")}'

    def add_topic(self, topic, schema):
        """Advertise a bag topic (`cfc_bag.bag.Topic`) with its ros2msg schema's bytes."""
        latched = topic.name in LATCHED_TOPICS or topic.type_name == PATH_TYPE
        self.channels[topic.channel_id] = self.server.add_channel(
            topic.name, 'cdr', topic.type_name, bytes(schema).decode(), 'ros2msg',
            latched=latched)

    def log(self, messages):
        """Send ``messages``: (channel id, sequence, log time [ns], publish time, data)."""
        channels = self.channels
        batch = [(channels[channel_id], log_time, bytes(data))
                 for channel_id, _, log_time, _, data in messages if channel_id in channels]
        if self.pace == 'real':
            for message in batch:
                self._wait_for(message[1])
                self.server.send((message,))
        else:
            self.server.send(batch)
        self.sent += len(batch)

    def report(self):
        """Return one line: what was streamed, and each client's share and drops."""
        clients = self.server.clients
        line = f'live view: {self.sent} messages sent'
        if not clients:
            return line + '; no client connected'
        return line + '; ' + '; '.join(
            f'client {c.name}: {c.sent} of {c.queued} sent, {c.dropped} dropped, '
            f'{c.unsent} unsent' for c in clients)

    def _wait_for(self, log_time):
        now = time.monotonic()
        if self._first is None:
            self._first = (log_time, now)
            return
        due = self._first[1] + (log_time - self._first[0]) * 1e-9
        if due > now:
            time.sleep(due - now)

    def close(self):
        """Stop the server: its clients have `foxglove_server.CLOSE_DRAIN` s to take theirs."""
        self.server.close()
