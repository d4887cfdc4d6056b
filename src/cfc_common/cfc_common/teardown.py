"""
A DDS participant's teardown that cannot hang the process.

Fast DDS 2.14 (the PyPI wheels' rmw_fastrtps) can livelock while it deletes a
participant: ``rmw_destroy_node`` waits in ``DomainParticipant::set_listener`` for a
discovery callback that waits for a lock the deleting thread keeps taking. Seen once in
this project's suite: a ``cfc-change`` process spun at 100 % of a core for 15 minutes in
``Node.destroy_node``. rclpy holds the GIL through the call, so neither a Python thread
nor a Python signal handler can step in; `faulthandler`'s watchdog is a C thread that
needs no GIL. Within `bounded_teardown`, a teardown that takes over ``seconds`` ends the
process with exit code 1 (``faulthandler``'s, its report discarded) instead of never.

Whatever must survive the process (a bag closed, a record written) is done before.
"""

from contextlib import contextmanager
import faulthandler
import os

TEARDOWN_TIMEOUT = 30.0  # [s] of wall time; a participant's deletion takes well under 1 s

_sink = None


@contextmanager
def bounded_teardown(seconds=TEARDOWN_TIMEOUT):
    """Run the block (node and context teardown); past ``seconds``, exit the process (1)."""
    global _sink
    if _sink is None:
        _sink = open(os.devnull, 'w')
    faulthandler.dump_traceback_later(seconds, repeat=False, file=_sink, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
