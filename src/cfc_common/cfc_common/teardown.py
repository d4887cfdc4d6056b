"""
A DDS participant's teardown that cannot hang the process.

Fast DDS 2.14 (the PyPI wheels' rmw_fastrtps) can livelock while it deletes a
participant: ``rmw_destroy_node`` waits in ``DomainParticipant::set_listener`` for a
discovery callback that waits for a lock. Seen in this project's suite: a ``cfc-change``
spun at 100 % of a core for 15 minutes in ``Node.destroy_node``, and another exited late.
rclpy holds the GIL through the call, so neither a Python thread nor a Python signal
handler can step in. Within `bounded_teardown`, a POSIX timer whose expiry runs libc's
``_exit`` in a thread of its own (``SIGEV_THREAD``: native code, no GIL) ends the process
with the exit code it was meant to have, ``seconds`` after the teardown began.

Whatever must survive the process (output flushed, a bag closed, a record written) is
done before.
"""

from contextlib import contextmanager
import ctypes
import ctypes.util
import sys

TEARDOWN_TIMEOUT = 30.0  # [s] of wall time; a participant's deletion takes well under 1 s

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2


class _SigEvent(ctypes.Structure):
    # glibc's struct sigevent on 64-bit Linux (64 bytes): the value, the signal, how to
    # notify, then the thread's function and attributes.
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('function', ctypes.c_void_p), ('attributes', ctypes.c_void_p),
                ('_pad', ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('seconds', ctypes.c_long), ('nanoseconds', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('interval', _TimeSpec), ('value', _TimeSpec)]


_libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)


@contextmanager
def bounded_teardown(seconds=TEARDOWN_TIMEOUT, code=1):
    """Run the block (node and context teardown); past ``seconds``, exit with ``code``."""
    for stream in (sys.stdout, sys.stderr):  # what was said is out before any _exit
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    event = _SigEvent(value=int(code) & 0xFF, notify=_SIGEV_THREAD,
                      function=ctypes.cast(_libc._exit, ctypes.c_void_p).value)
    timer = ctypes.c_void_p()
    if _libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        raise OSError(ctypes.get_errno(), 'timer_create failed')
    whole = int(seconds)
    expiry = _ITimerSpec(value=_TimeSpec(whole, int((seconds - whole) * 1e9)))
    try:
        if _libc.timer_settime(timer, 0, ctypes.byref(expiry), None) != 0:
            raise OSError(ctypes.get_errno(), 'timer_settime failed')
        yield
    finally:
        _libc.timer_delete(timer)
