"""
A `BagWriter` in a process of its own, forked when the bag starts: the writing off the run's core.

Of a 5-robot direct run's stepping, about a sixth was the bag's own work after the
messages were encoded: the MCAP records, their chunk index, zstd, the file's writes. A
`ForkedBagWriter` is forked when its bag starts; the child holds the `BagWriter` and the
run hands it what `BagWriter.write_batch` would take, some 256 KiB at a time (pickled into
memory both share; a pipe says where), so it is written on the machine's other core
while the run steps. The bag it writes is `BagWriter`'s, byte for byte, for the same messages
and flushes.

It keeps `BagWriter`'s promises, and one more:
- A failed write (a full disk) closes the bag with the chunks that reached the file whole,
  in the child, as `BagWriter` does; the run learns of it at its next hand-over (a few
  steps later) and every later call raises the same `BagWriteError`. Its ``failed_at`` is
  the log time [ns] of the last batch handed to the bag then (its chunk's last).
- A run killed (SIGKILL), or ending without `close`, leaves a bag that is closed: the
  child writes what it was handed, the summary and ``metadata.yaml`` when its pipe ends.
  Only what the run had not handed over yet is lost: up to 256 KiB, and no more than
  ``flush_period`` of it (it hands over at least that often, as `BagWriter` flushes).
- The child ignores SIGINT and SIGTERM: a terminal's Ctrl-C, or a signal to the run's
  process group, is the run's to handle; it then closes the bag.
- A child killed (SIGKILL) leaves the bag as a killed `BagWriter` leaves it (unfinished,
  for ``cfc-bag recover``); the run's next call raises `BagWriteError` saying so.

``tap`` (optional) sees every message in the child as it is written: ``tap.topic(topic,
definition)`` for each topic (a `bag.Topic`, its ``.msg`` definition's bytes),
``tap.batch(messages, log_time)`` for each batch of (`bag.Topic`, data), and
``tap.finish()`` when the bag is closed, whose value (pickled back) is `close`'s. A run
so has its bag decoded as it is written (`cfc_analysis.analysis.RunTap`). A tap that
raises is dropped (`close` then returns None); the bag is written all the same.

Without ``os.fork``, beside other threads (a fork would copy their locks, held), or when
`disable` was called (a matrix's runs fill every core), `start_bag_writer` gives the
plain `BagWriter`.
"""

import fcntl
import mmap
from multiprocessing.connection import Connection
import os
import pickle
import signal
import sys
import threading
import time

from .bag import BagWriteError, BagWriter, recover_hint

# How much the run gathers before it hands it over [bytes of message data].
HAND_OVER = 256 * 1024
# What the pipe to the child holds (Linux's default limit, /proc/sys/fs/pipe-max-size).
PIPE_SIZE = 1024 * 1024
# The hand-overs go through memory both processes share, SLOTS slots of SLOT bytes each:
# the pipe only says which slot holds the next one (a 64 KiB write to a pipe cost about
# 140 us here, the copy into memory 4 us; a write that wakes the child, about 100 us,
# whatever its size: so a hand-over is large), and the child gives each slot back once it
# has written what it held. The run waits for the child only when every slot is taken. A
# hand-over larger than a slot (a step of hundreds of vehicles) goes through the pipe.
SLOT = 512 * 1024
SLOTS = 8
# Whether `start_bag_writer` forks (`disable`).
_ENABLED = True


def disable():
    """Write bags in the run's own process (a matrix's runs fill every core)."""
    global _ENABLED
    _ENABLED = False


def fork_is_safe():
    """Whether this process may fork a helper: ``os.fork``, and no other thread (its locks)."""
    return hasattr(os, 'fork') and threading.active_count() == 1


def fork_helper():
    """Flush this process's stdio (a child must not write it again) and fork; the pid."""
    sys.stdout.flush()
    sys.stderr.flush()
    return os.fork()


def can_fork():
    """Whether a `ForkedBagWriter` may be started here and now."""
    return _ENABLED and fork_is_safe()


def start_bag_writer(folder, flush_period=0.25, chunk_size=256 * 1024, tap=None):
    """
    Return a `ForkedBagWriter` where one can be forked (`can_fork`), else a `BagWriter`.

    Either one's `close` returns ``tap.finish()``'s value or None (a `BagWriter` has no
    tap): the caller reads the bag then.
    """
    if can_fork():
        return ForkedBagWriter(folder, flush_period, chunk_size, tap)
    return BagWriter(folder, flush_period=flush_period, chunk_size=chunk_size)


class ForkedBagWriter:
    """
    The `BagWriter` of ``folder`` in a child process, forked now.

    Its calls are `BagWriter`'s: `add_topic` (which returns a topic's handle, for
    `write_batch`), `write_batch`, `write`, `flush`, `close`; ``folder``, ``path`` and
    ``error`` too. Raises what `BagWriter` raises when the bag cannot start.
    """

    def __init__(self, folder, flush_period=0.25, chunk_size=256 * 1024, tap=None):
        self.folder = os.path.abspath(folder)
        name = os.path.basename(self.folder)
        self.path = os.path.join(self.folder, f'{name}_0.mcap')
        self.error = None
        self.failed_at = None  # the log time [ns] of the last batch before a failed write
        self.closed = False
        # what waits to be handed over, in flat lists (pickled several times faster than a
        # list of batches of pairs): each batch's log and publish time and its number of
        # messages; every message's handle and data
        self._times, self._counts, self._handles, self._data = [], [], [], []
        self._pending_bytes = 0
        self._flush_period = flush_period
        self._handed = time.monotonic()
        self._result = None
        self._registered = 0  # topics registered
        self._unsettled = 0  # of them, not answered yet
        self._ring = mmap.mmap(-1, SLOT * SLOTS)  # shared with the child (MAP_SHARED)
        self._free = list(range(SLOTS))  # the slots the child has given back
        orders_read, orders_write = os.pipe()
        _widen(orders_write)
        answers_read, answers_write = os.pipe()
        freed_read, freed_write = os.pipe()
        pid = fork_helper()
        if pid == 0:  # the writer: never returns
            for fd in (orders_write, answers_read, freed_read):
                os.close(fd)
            _child(Connection(orders_read, writable=False),
                   Connection(answers_write, readable=False),
                   (folder, flush_period, chunk_size), tap, (self._ring, freed_write))
        for fd in (orders_read, answers_write, freed_write):
            os.close(fd)
        self._freed = freed_read
        self.pid = pid
        self._orders = Connection(orders_write, readable=False)
        self._answers = Connection(answers_read, writable=False)
        try:
            self._answer()  # the bag started, or what BagWriter raised
        except BaseException:
            self._end()
            raise

    def add_topic(self, name, type_name, offered_qos, type_hash, definition=None):
        """
        Register a topic (`BagWriter.add_topic`); return its handle for `write_batch`.

        Not waited for (a round trip to the child took about a millisecond here, and a
        run registers its thirty topics at once): what `BagWriter.add_topic` raises is
        raised by the next call that writes, flushes or closes.
        """
        self._send(('topic', (name, type_name, offered_qos, type_hash, definition)))
        self._unsettled += 1
        self._registered += 1
        return self._registered - 1

    def write(self, topic, data, log_time, publish_time):
        """Write one serialized message (`BagWriter.write`)."""
        self.write_batch([(topic, data)], log_time, publish_time)

    def write_batch(self, messages, log_time, publish_time):
        """Hand over ``messages``, a list of (handle, data) of one instant [ns]."""
        self._check()
        if self._unsettled:
            self._settle()
        handles, data = zip(*messages) if messages else ((), ())
        self._times += (log_time, publish_time)
        self._counts.append(len(data))
        self._handles += handles
        self._data += data
        self._pending_bytes += sum(map(len, data))
        if self._pending_bytes >= HAND_OVER or \
                time.monotonic() - self._handed >= self._flush_period:
            self._hand_over()

    def flush(self):
        """Hand over what waits, and have the open chunk written now (`BagWriter.flush`)."""
        self._settle()
        self._hand_over()
        self._send(('flush', None))
        self._answer()

    def close(self):
        """
        Finish the bag (`BagWriter.close`) and end the child; return ``tap.finish()``'s value.

        Raises `BagWriteError` as `BagWriter.close` does, or for a failed write the run
        had not heard of yet; does nothing (None) on a closed bag, a failed one too.
        """
        if self.closed:
            return None
        try:
            if self.error is None:  # (an error is raised once it is known)
                self._settle()
                self._hand_over()
                self._send(('close', None))
                self._result = self._answer()
        finally:
            self.closed = True
            self._end()
        return self._result

    def _hand_over(self):
        if self._counts:
            data = pickle.dumps(('batches', (self._times, self._counts, self._handles,
                                             self._data)), protocol=pickle.HIGHEST_PROTOCOL)
            self._times, self._counts, self._handles, self._data = [], [], [], []
            self._pending_bytes = 0
            if len(data) <= SLOT:
                slot = self._slot()
                self._ring[slot * SLOT:slot * SLOT + len(data)] = data
                self._send(('slot', (slot, len(data))))
            else:
                self._send(data)
        self._handed = time.monotonic()
        if self._answers.poll():  # a word from the writer now is a failed write
            self._answer()

    def _check(self):
        if self.error is not None:
            raise BagWriteError(self.error)
        if self.closed:
            raise BagWriteError(f'{self.path}: the bag is closed')

    def _settle(self):
        """Take the child's answers to the topics registered since the last call."""
        while self._unsettled:
            self._unsettled -= 1
            self._answer()

    def _slot(self):
        """Return a free slot of the shared memory, waiting for the child to free one."""
        while not self._free:
            try:
                freed = os.read(self._freed, SLOTS)
            except OSError:
                freed = b''
            if not freed:  # the child is gone
                self._lost()
            self._free.extend(freed)
        return self._free.pop()

    def _send(self, order):
        """Send ``order`` (or its pickled bytes) to the child."""
        self._check()
        try:
            self._orders.send_bytes(order if isinstance(order, bytes) else
                                    pickle.dumps(order, protocol=pickle.HIGHEST_PROTOCOL))
        except OSError:
            self._lost()

    def _answer(self):
        """Return the child's answer to the last order; raise what it raised."""
        try:
            kind, value = pickle.loads(self._answers.recv_bytes())
        except (EOFError, OSError):
            self._lost()
        if kind == 'failed':  # a batch's write: the bag is closed, the run is told
            self.error, self.failed_at = value
            raise BagWriteError(self.error)
        if kind == 'raised':
            raise value
        return value

    def _lost(self):
        """Raise the `BagWriteError` of a child gone without a word: how, and the bag left."""
        self.error = f'{self.path}: the bag writer process ended ({self._ending()}); the ' \
                     f'bag is left unfinished: {recover_hint(self.folder)}'
        raise BagWriteError(self.error)

    def _ending(self):
        try:
            pid, status = os.waitpid(self.pid, 0)
        except ChildProcessError:
            return 'reaped elsewhere'
        self.pid = None
        if os.WIFSIGNALED(status):
            return f'killed by {signal.Signals(os.WTERMSIG(status)).name}'
        return f'exit code {os.WEXITSTATUS(status)}'

    def _end(self):
        for connection in (self._orders, self._answers):
            connection.close()
        if self._freed is not None:
            os.close(self._freed)
            self._freed = None
        self._ring.close()
        if self.pid is not None:
            try:
                os.waitpid(self.pid, 0)
            except ChildProcessError:
                pass
            self.pid = None


def _widen(fd):
    """Let the pipe hold `PIPE_SIZE` (Linux), so the run goes on while the child writes."""
    try:
        fcntl.fcntl(fd, getattr(fcntl, 'F_SETPIPE_SZ', 1031), PIPE_SIZE)
    except OSError:  # a smaller limit (/proc/sys/fs/pipe-max-size): the run waits more
        pass


def _child(orders, answers, arguments, tap, shared):
    code = 1
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)
        code = _serve(orders, answers, arguments, tap, shared)
    except BaseException:  # noqa: B902 (the writer's end: the run reads the pipe's end)
        code = 1
    finally:
        os._exit(code)


def _serve(orders, answers, arguments, tap, shared):
    def answer(kind, value):
        answers.send_bytes(pickle.dumps((kind, value), protocol=pickle.HIGHEST_PROTOCOL))

    ring, freed = shared

    folder, flush_period, chunk_size = arguments
    try:
        writer = BagWriter(folder, flush_period=flush_period, chunk_size=chunk_size)
    except Exception as error:  # noqa: B902 (what BagWriter raised, raised in the run)
        answer('raised', _picklable(error))
        return 1
    answer('ok', None)
    topics = []  # handle -> bag.Topic
    failed = False
    last = None  # the log time of the last batch handed to the writer [ns]
    while True:
        try:
            kind, value = pickle.loads(orders.recv_bytes())
        except EOFError:  # the run is gone (killed): its bag is closed all the same
            break
        if kind == 'slot':  # a hand-over in the shared memory: read, its slot given back
            slot, length = value
            with memoryview(ring) as view:
                kind, value = pickle.loads(view[slot * SLOT:slot * SLOT + length])
            os.write(freed, bytes([slot]))
        if kind == 'batches':
            if failed:
                continue  # handed over before the run heard of it: not written
            times, counts, handles, data = value
            start = 0
            for k, count in enumerate(counts):
                log_time, publish_time = times[2 * k], times[2 * k + 1]
                batch = [(topics[handle], message) for handle, message in
                         zip(handles[start:start + count], data[start:start + count])]
                start += count
                last = log_time
                try:
                    writer.write_batch(batch, log_time, publish_time)
                except BagWriteError as error:
                    failed = True
                    answer('failed', (str(error), log_time))
                    break
                tap = _fed(tap, 'batch', batch, log_time)
        elif kind == 'topic':
            try:
                topic = writer.add_topic(*value)
            except Exception as error:  # noqa: B902 (what BagWriter raised, raised in the run)
                topics.append(None)  # (its handle taken: the run stops at its next call)
                answer('raised', _picklable(error))
                continue
            topics.append(topic)
            tap = _fed(tap, 'topic', topic, writer.definitions[topic.type_name])
            answer('ok', len(topics) - 1)
        elif kind == 'flush':
            if not failed:
                try:
                    writer.flush()
                except BagWriteError as error:
                    failed = True
                    answer('failed', (str(error), last))
                    continue
                answer('ok', None)
        elif kind == 'close':
            try:
                writer.close()
            except BagWriteError as error:
                answer('failed', (str(error), last))
                return 1
            try:
                answer('ok', _fed_result(tap))
            except (pickle.PicklingError, TypeError, AttributeError):  # it cannot come back
                answer('ok', None)
            return 0
    if not failed:
        writer.close()
    return 0


def _fed(tap, method, *arguments):
    """Call ``tap.method(*arguments)``; return the tap, or None once it has raised."""
    if tap is None:
        return None
    try:
        getattr(tap, method)(*arguments)
        return tap
    except Exception:  # noqa: B902 (a tap never stops the bag: close returns None)
        return None


def _fed_result(tap):
    if tap is None:
        return None
    try:
        return tap.finish()
    except Exception:  # noqa: B902 (as _fed)
        return None


def _picklable(error):
    try:
        pickle.loads(pickle.dumps(error))
        return error
    except Exception:  # noqa: B902 (its words, then)
        return BagWriteError(f'{type(error).__name__}: {error}')
