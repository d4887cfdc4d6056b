"""
A live view of a run for Foxglove: every topic the bag records, served as it is written.

`FoxgloveView` is the bag writer's mirror (`cfc_bag.bag.BagWriter`): each topic the bag
registers is advertised on a Foxglove WebSocket server (``foxglove-sdk``, protocol
``foxglove.websocket.v1``) with the same ``ros2msg`` schema the bag holds and ``cdr``
encoding, and each message goes out as the bag gets it, with its log time. So the live
view is the bag's content, in both engines: in the recorder's process for a run over
DDS (on the host with the recorder, with ``--nodes``), in the run's own process for the
direct engine, which streams at the simulated pace or, with ``pace='real'``, waits so
that the simulated time never runs ahead of the wall's.

A client too slow for the stream loses the oldest messages (the SDK keeps a backlog of
`BACKLOG` per client and drops the oldest data first), so the run is never slowed by a
viewer; the server is bound to ``host`` (default this machine only).

The port is checked before anything starts (`check_port`): out of range, or taken, one
line and exit 2.
"""

import errno
import socket
import time

DEFAULT_PORT = 8765
DEFAULT_HOST = '127.0.0.1'
BACKLOG = 1024  # messages queued per client before the oldest are dropped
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
                                                message_backlog_size=BACKLOG)
        except Exception as error:  # noqa: B902 (the SDK's own error type)
            raise LiveViewError(f'foxglove: cannot serve on {host}:{port} ({error})') from None
        self.host, self.port, self.pace = host, self.server.port, pace
        self.channels = {}  # bag channel id -> foxglove Channel
        self.sent = 0
        self._first = None  # (log time [ns], wall time [s]) of the first message

    @property
    def url(self):
        """Return the address a Foxglove client opens."""
        return f'ws://{self.host}:{self.port}'

    def add_topic(self, topic, schema):
        """Advertise a bag topic (`cfc_bag.bag.Topic`) with its ros2msg schema's bytes."""
        foxglove = self._foxglove
        self.channels[topic.channel_id] = foxglove.Channel(
            topic.name, message_encoding='cdr', context=self.context,
            schema=foxglove.Schema(name=topic.type_name, encoding='ros2msg', data=schema))

    def log(self, messages):
        """Send ``messages``: (channel id, sequence, log time [ns], publish time, data)."""
        for channel_id, _, log_time, _, data in messages:
            channel = self.channels.get(channel_id)
            if channel is None:
                continue
            if self.pace == 'real':
                self._wait_for(log_time)
            channel.log(data if isinstance(data, bytes) else bytes(data), log_time=log_time)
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
