"""
Writing bags the way rosbag2 (Jazzy, MCAP storage) writes them.

A bag is a folder ``<bag>/`` holding ``<bag>_0.mcap`` and ``metadata.yaml``
(``rosbag2_bagfile_information``, version 9). The MCAP file has profile ``ros2``; one
schema per type (``pkg/msg/Type``, encoding ``ros2msg``, the complete definition); one
channel per topic (encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``); messages as received, ``log_time`` the receive time and
``publish_time`` the source time; a metadata record ``rosbag2`` holding the bag's
metadata. The writer flushes a chunk at least every ``flush_period`` seconds, so a writer
killed with SIGKILL loses at most that much; `recover_bag` makes a new, complete bag of
such a file (and never changes it).

A write that fails (a full disk) closes the bag with what reached the file before it: the
writer keeps room for that (`_Reserve`), cuts the file after its last complete chunk,
writes the summary and ``metadata.yaml``, and raises `BagWriteError`, one line saying so.

Bags are read through `check_bag`: a folder that is not a complete rosbag2 MCAP bag (no
MCAP magic at a file's start, none at its end: truncated, no or a wrong
``metadata.yaml``, an unreadable summary) raises `BagError`, one line naming the file and
what is wrong. `bag_messages` then reads the messages of chosen topics and `Decoder`
decodes them with the definitions stored in the bag.
"""

from collections import defaultdict, namedtuple
import errno
import os
import struct
import tempfile
import time
import zlib

from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml
import zstandard

from .msgdefs import full_definition

LIBRARY = 'cfc recorder'
METADATA_VERSION = 9
# QoS enum names as rosbag2 writes them in version 9 metadata.
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
               5: 'best_available'}
_INFINITE = 0x7FFFFFFFFFFFFFFF
MCAP_MAGIC = b'\x89MCAP0\r\n'
# Room kept on the bag's file system to close it after a failed write [bytes]: this, and
# as much again as the chunk index and the topics' share of the summary and metadata.
RESERVE_BASE = 128 * 1024
_RESERVE_STEP = 64 * 1024


class BagError(ValueError):
    """A bag that cannot be read or recovered; the message is one line naming the file."""


class BagWriteError(OSError):
    """A bag write that failed (a full disk); the message is one line: what was kept where."""


def _duration(nanoseconds):
    # rosbag2 writes an infinite duration as the largest sec/nsec it knows.
    if nanoseconds >= _INFINITE or nanoseconds < 0:
        return {'sec': 2147483647, 'nsec': 4294967295}
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def qos_to_dict(qos):
    """Return a QoS profile as rosbag2's version-9 metadata mapping (plain values)."""
    def ns(value):
        return getattr(value, 'nanoseconds', value)
    return {
        'history': _HISTORY.get(int(qos.history), 'unknown'),
        'depth': int(qos.depth),
        'reliability': _RELIABILITY.get(int(qos.reliability), 'unknown'),
        'durability': _DURABILITY.get(int(qos.durability), 'unknown'),
        'deadline': _duration(ns(qos.deadline)),
        'lifespan': _duration(ns(qos.lifespan)),
        'liveliness': _LIVELINESS.get(int(qos.liveliness), 'unknown'),
        'liveliness_lease_duration': _duration(ns(qos.liveliness_lease_duration)),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def as_discovered(qos):
    """
    Return a `qos_to_dict` mapping as a subscriber sees the publisher's offer on the graph.

    rmw reports a discovered endpoint's history as unknown with depth 0, its liveliness
    as automatic, and a system-default (0) deadline, lifespan or lease as infinite: this
    is what the recorder writes, so a bag written without DDS writes it too.
    """
    def infinite(duration):
        return _duration(_INFINITE) if duration == {'sec': 0, 'nsec': 0} else duration
    return dict(qos, history='unknown', depth=0, liveliness='automatic',
                deadline=infinite(qos['deadline']), lifespan=infinite(qos['lifespan']),
                liveliness_lease_duration=infinite(qos['liveliness_lease_duration']))


_MESSAGE_HEADER = struct.Struct('<BQHIQQ')  # MCAP Message record: opcode, length, fields
_MESSAGE_OPCODE = 0x05


class _PackedIndex(MessageIndex):
    """A chunk's message index for one channel, written in one pack (not two per entry)."""

    def write(self, stream):
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [value for entry in self.records for value in entry]
        stream.write(struct.pack(f'<{len(flat)}Q', *flat))
        stream.finish_record()


class _RawRecord:
    """An already serialized record, written as it is (`_SpilledChunkIndex`)."""

    def __init__(self, data):
        self.data = data

    def write(self, stream):
        stream.write(self.data)


class _SpilledChunkIndex:
    """
    The Writer's list of chunk indices, kept in an unnamed file instead of in memory.

    mcap's Writer holds one ChunkIndex object (with a dict over the chunk's channels) per
    chunk until `finish` writes them into the summary: a recorder that closes a chunk
    every flush period or every ``chunk_size`` bytes grew by that much for as long as it
    ran. Here each index is serialized when its chunk is written (the same bytes `finish`
    would write) and appended to a file with no name in the bag folder, which the kernel
    removes when it is closed or the process dies; `finish` reads them back in order.
    """

    def __init__(self, folder):
        self._file = tempfile.TemporaryFile(dir=folder, buffering=0)
        self._builder = RecordBuilder()
        self.count = 0
        self.size = 0  # bytes of whole indices in the file

    def append(self, chunk_index):
        chunk_index.write(self._builder)
        data = self._builder.end()
        try:
            _write_all(self._file.fileno(), data, self.size)
        except OSError:
            _cut(self._file.fileno(), self.size)  # an index is there whole or not at all
            raise
        self.size += len(data)
        self.count += 1

    def __len__(self):
        return self.count

    def __iter__(self):
        self._file.seek(0)
        data = self._file.read(self.size)
        if data:
            yield _RawRecord(data)

    def close(self):
        self._file.close()


def _write_all(fd, data, offset=None):
    """Write every byte of ``data`` to ``fd`` (at ``offset``) or raise the OSError."""
    view = memoryview(data)
    while view:
        written = os.write(fd, view) if offset is None else os.pwrite(fd, view, offset)
        view = view[written:]
        if offset is not None:
            offset += written


def _cut(fd, size):
    try:
        os.ftruncate(fd, size)
    except OSError:
        pass


class _FileStream:
    """
    The MCAP file without a buffer in between: ``tell`` is what the kernel has taken.

    mcap's Writer writes a chunk as a few records of its own size, so no buffer is
    needed; without one, a write that fails leaves the file cut at a known place (a
    buffered file keeps part of it for a later write).
    """

    def __init__(self, path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self.position = 0

    def write(self, data):
        try:
            _write_all(self.fd, data)
        finally:
            self.position = os.lseek(self.fd, 0, os.SEEK_CUR)
        return len(data)

    def tell(self):
        return self.position

    def flush(self):
        pass

    def cut(self, size):
        """Drop everything after the first ``size`` bytes; go on writing from there."""
        os.ftruncate(self.fd, size)
        self.position = os.lseek(self.fd, size, os.SEEK_SET)

    def close(self):
        if self.fd is not None:
            fd, self.fd = self.fd, None
            os.close(fd)


class _Reserve:
    """
    Room on the bag's file system for closing it after a failed write: an unnamed file.

    Allocated when the bag opens and grown with what closing it needs (`BagWriter`); a
    failed write releases it, so a full disk still takes the summary and
    ``metadata.yaml``. The kernel frees it when it is closed or the process dies.
    """

    def __init__(self, folder, size):
        self._file = tempfile.TemporaryFile(dir=folder, buffering=0)
        self.size = 0
        self.grow(size)

    def grow(self, size):
        if self._file is None or size <= self.size:
            return
        size = -(-size // _RESERVE_STEP) * _RESERVE_STEP
        try:
            os.posix_fallocate(self._file.fileno(), 0, size)
        except OSError as error:
            if error.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
            _write_all(self._file.fileno(), bytes(size - self.size), self.size)
        self.size = size

    def release(self):
        if self._file is not None:
            self._file.close()
            self._file = None


class _FastWriter(Writer):
    """
    mcap's Writer with `add_messages`, a leaner `add_message` for chunked files.

    mcap 1.6's `add_message` builds a record object and writes it field by field (about
    5 us per message, a third of a direct run's writing); `add_messages` writes the same
    Message records, the same chunk message index entries (`_PackedIndex`) and the same
    statistics, each in one pack, for several messages at once.
    It uses the Writer's private chunk builder and statistics (mcap pinned in
    requirements.lock); ``test/test_bag.py`` reads every record back with mcap's and
    rosbags' readers. With ``index_folder`` the chunk indices wait for the summary in a
    file there (`_SpilledChunkIndex`), not in memory.

    It keeps account of what is in the file: ``flushed_end``, the end of the last
    chunk written whole (and its message indices), and the messages up to there, so that
    after a failed write `discard_unflushed` can make the summary of those alone.
    """

    def __init__(self, stream, index_folder=None, **kwargs):
        super().__init__(stream, **kwargs)
        self.spilled_index = None
        if index_folder is not None:
            self.spilled_index = self._Writer__chunk_indices = _SpilledChunkIndex(index_folder)
        self.flushed_end = 0
        self.flushed_counts = defaultdict(int)  # channel id -> messages in whole chunks
        self.flushed_chunks = 0
        self.flushed_times = None  # (first, last) log time in whole chunks [ns]

    def start(self, *args, **kwargs):
        super().start(*args, **kwargs)
        self.flushed_end = self._Writer__stream.tell()

    def _Writer__finalize_chunk(self):  # the Writer's own, with the account kept
        builder = self._Writer__chunk_builder
        if builder.num_messages == 0:
            return
        counts = [(channel_id, len(index.records))
                  for channel_id, index in builder.message_indices.items()]
        times = builder.message_start_time, builder.message_end_time
        Writer._Writer__finalize_chunk(self)
        self.flushed_end = self._Writer__stream.tell()
        self.flushed_chunks += 1
        for channel_id, count in counts:
            self.flushed_counts[channel_id] += count
        if self.flushed_times is None:
            self.flushed_times = times
        else:
            self.flushed_times = (min(self.flushed_times[0], times[0]),
                                  max(self.flushed_times[1], times[1]))

    @property
    def flushed_messages(self):
        return sum(self.flushed_counts.values())

    def discard_unflushed(self):
        """Forget what did not reach the file whole: the summary is then of the rest."""
        self._Writer__chunk_builder.reset()
        self._Writer__record_builder = RecordBuilder()
        statistics = self._Writer__statistics
        statistics.channel_message_counts = defaultdict(int, self.flushed_counts)
        statistics.message_count = self.flushed_messages
        statistics.chunk_count = self.flushed_chunks
        statistics.metadata_count = 0
        statistics.message_start_time, statistics.message_end_time = \
            self.flushed_times or (0, 0)
        self._Writer__metadata_indexes = []
        self._Writer__summary_offsets = []

    def finish(self):
        super().finish()
        self.close_index()

    def close_index(self):
        if self.spilled_index is not None:
            self.spilled_index.close()

    def add_messages(self, messages, first_log, last_log):
        """
        Add ``messages``, a list of (channel id, sequence, log time, publish time, data).

        ``first_log`` and ``last_log`` are the least and greatest of their log times [ns]:
        a direct step's messages share one, a recorder's take from one subscription has
        one each.
        """
        builder = self._Writer__chunk_builder
        statistics = self._Writer__statistics
        if statistics.message_count == 0 or first_log < statistics.message_start_time:
            statistics.message_start_time = first_log
        if last_log > statistics.message_end_time:
            statistics.message_end_time = last_log
        statistics.message_count += len(messages)
        if builder.num_messages == 0 or first_log < builder.message_start_time:
            builder.message_start_time = first_log
        if last_log > builder.message_end_time:
            builder.message_end_time = last_log
        builder.num_messages += len(messages)
        counts = statistics.channel_message_counts
        indices = builder.message_indices
        stream = builder.record_writer._buffer
        write, tell, pack = stream.write, stream.tell, _MESSAGE_HEADER.pack
        for channel_id, sequence, log_time, publish_time, data in messages:
            counts[channel_id] += 1
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _PackedIndex(channel_id=channel_id, records=[])
            index.records.append((log_time, tell()))
            write(pack(_MESSAGE_OPCODE, 22 + len(data), channel_id, sequence, log_time,
                       publish_time))
            write(data)
        if tell() > self._Writer__chunk_size:
            self._Writer__finalize_chunk()


class Topic:
    """A recorded topic: name, type, offered QoS (list of dicts), type hash, count."""

    def __init__(self, name, type_name, offered_qos, type_hash, channel_id):
        self.name = name
        self.type_name = type_name
        self.offered_qos = offered_qos
        self.type_hash = type_hash
        self.channel_id = channel_id
        self.count = 0


class BagWriter:
    """
    Writes one rosbag2 bag folder with MCAP storage.

    Parameters
    ----------
    folder : str
        The bag folder; must not exist yet (or be empty).
    flush_period : float
        Longest time [s] a message waits in memory before it reaches the file.
    mirror : object, optional
        A live view of the bag (`cfc_bringup.live_view.FoxgloveView`): told of every
        topic, ``mirror.add_topic(topic, schema bytes)``, and given every batch of
        messages before it is written, ``mirror.log([(channel id, sequence, log time,
        publish time, data)])``.

    A write that fails (`OSError`: a full disk, an I/O error) closes the bag with what
    reached the file before it (`_fail`) and raises `BagWriteError`; so does every write
    after it. ``error`` is then its one-line message.

    """

    def __init__(self, folder, flush_period=0.25, chunk_size=256 * 1024, mirror=None):
        self.mirror = mirror  # a live view of what is written (`add_topic`, `log`)
        self.folder = os.path.abspath(folder)
        os.makedirs(self.folder, exist_ok=True)
        if os.listdir(self.folder):
            raise ValueError(f'{self.folder}: bag folder is not empty')
        name = os.path.basename(self.folder)
        self.file_name = f'{name}_0.mcap'
        self.path = os.path.join(self.folder, self.file_name)
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self._pending = False  # messages written since the last flush
        self._schemas = {}
        self.definitions = {}  # type name -> its ros2msg schema's bytes
        self.topics = {}
        self.start_time = None
        self.end_time = None
        self.closed = False
        self.error = None
        self.failed_at = None  # (a forked writer's: here the failed call is the run's own)
        self.custom_data = {}
        self._topic_bytes = 0  # what the topics add to the summary and metadata [bytes]
        self._stream = _FileStream(self.path)
        self._reserve = None
        try:
            self._reserve = _Reserve(self.folder, RESERVE_BASE)
            self._writer = _FastWriter(self._stream, index_folder=self.folder,
                                       chunk_size=chunk_size,
                                       compression=CompressionType.ZSTD)
            self._writer.start(profile='ros2', library=LIBRARY)
        except OSError as error:
            # Nothing is left behind of a bag that could not start.
            if self._reserve is not None:
                self._reserve.release()
            self._stream.close()
            os.remove(self.path)
            raise BagWriteError(f'{self.path}: cannot start the bag '
                                f'({_reason(error)})') from error

    def add_topic(self, name, type_name, offered_qos, type_hash, definition=None):
        """
        Register a topic (once); ``offered_qos`` is a list of `qos_to_dict` mappings.

        ``definition`` is the type's full ``.msg`` text; by default the installed one's
        (`msgdefs.full_definition`).
        """
        if name in self.topics:
            return self.topics[name]
        self._check_open()
        qos_text = yaml.safe_dump(offered_qos, sort_keys=False)
        try:
            if type_name not in self._schemas:
                data = definition.encode() if definition is not None else \
                    full_definition(type_name).encode()
                self._schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding='ros2msg', data=data)
                self.definitions[type_name] = data
                self._topic_bytes += len(data) + 100
            channel_id = self._writer.register_channel(
                topic=name, message_encoding='cdr', schema_id=self._schemas[type_name],
                metadata={'offered_qos_profiles': qos_text, 'topic_type_hash': type_hash})
            # Its channel in the summary, its entry in the metadata record and file.
            self._topic_bytes += 3 * (len(qos_text) + len(name) + len(type_hash) + 200)
            self._keep_room()
        except OSError as error:
            raise self._fail(error) from error
        topic = Topic(name, type_name, offered_qos, type_hash, channel_id)
        self.topics[name] = topic
        if self.mirror is not None:
            self.mirror.add_topic(topic, self.definitions[type_name])
        return topic

    def write(self, topic, data, log_time, publish_time):
        """Write one serialized (CDR) message; times in nanoseconds."""
        self.write_batch([(topic, data)], log_time, publish_time)

    def write_batch(self, messages, log_time, publish_time):
        """
        Write ``messages``, a list of (topic, data), all of one instant [ns].

        What `write` does for each, with the bookkeeping done once per batch (the direct
        engine writes a step's messages so).
        """
        batch = []
        for topic, data in messages:
            batch.append((topic.channel_id, topic.count, log_time, publish_time, data))
            topic.count += 1
        self._add(batch, log_time, log_time)

    def write_records(self, topic, records):
        """
        Write ``records``, a list of (log time, publish time, data) of one topic [ns].

        What `write` does for each, with the bookkeeping done once (the recorder writes
        what it takes from one subscription in one go so).
        """
        if not records:
            return
        channel, first_sequence = topic.channel_id, topic.count
        topic.count += len(records)
        self._add([(channel, first_sequence + k, log_time, publish_time, data)
                   for k, (log_time, publish_time, data) in enumerate(records)],
                  min(record[0] for record in records), max(record[0] for record in records))

    def _add(self, messages, first_log, last_log):
        if self.closed:
            self._check_open()
        if self.mirror is not None:  # (channel, sequence, log time, publish time, data)
            self.mirror.log(messages)
        try:
            self._writer.add_messages(messages, first_log, last_log)
            self._pending = True
            if self.start_time is None or first_log < self.start_time:
                self.start_time = first_log
            if self.end_time is None or last_log > self.end_time:
                self.end_time = last_log
            if time.monotonic() - self._last_flush >= self.flush_period:
                self.flush()
        except OSError as error:
            if isinstance(error, BagWriteError):
                raise
            raise self._fail(error) from error

    def flush(self):
        """Write the open chunk to the file now."""
        self._check_open()
        try:
            self._writer.flush()
            self._keep_room()
        except OSError as error:
            raise self._fail(error) from error
        self._last_flush = time.monotonic()
        self._pending = False

    def flush_if_due(self):
        """
        Flush if a message has waited ``flush_period`` or more; for an idle writer.

        A write flushes when the period is over, so when the messages stop, the last
        ones wait for this (the recorder calls it after every wait).
        """
        if self._pending and time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def _check_open(self):
        if self.closed:
            raise BagWriteError(self.error or f'{self.path}: the bag is closed')

    def _keep_room(self):
        """Grow the reserve to what closing the bag takes: summary, metadata, run record."""
        index = self._writer.spilled_index
        self._reserve.grow(RESERVE_BASE + (index.size if index else 0) + self._topic_bytes)

    def metadata(self):
        """Return the ``rosbag2_bagfile_information`` mapping of what was written."""
        return bag_metadata(self.file_name, self.topics.values(), self.start_time,
                            self.end_time, self.custom_data)

    def close(self):
        """
        Finish the MCAP file (summary, footer) and write ``metadata.yaml``.

        Raises `BagWriteError` if that fails (the bag is then closed as `_fail` says);
        does nothing on a closed bag, a failed one too.
        """
        if self.closed:
            return
        try:
            self._reserve.release()  # its room is for what comes now
            info = self.metadata()
            self._writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                info, sort_keys=False)})
            self._writer.finish()
            self._stream.close()
        except OSError as error:
            raise self._fail(error) from error
        self.closed = True
        try:
            write_metadata_file(self.folder, info)
        except OSError as error:
            self.error = (f'{os.path.join(self.folder, "metadata.yaml")}: write failed '
                          f'({_reason(error)}); {self.path} is complete: '
                          f'{recover_hint(self.folder)}')
            raise BagWriteError(self.error) from error

    def _fail(self, error):
        """
        Close the bag after the failed write ``error``; return the `BagWriteError` to raise.

        The reserve is released, the file cut after its last whole chunk and given the
        summary and footer of what is before the cut, and ``metadata.yaml`` written for
        it. If even that fails, the file is left cut there (no footer) and the message
        says how to recover it.
        """
        self._reserve.release()
        writer = self._writer
        try:
            writer.discard_unflushed()
            self._stream.cut(writer.flushed_end)
            for topic in self.topics.values():
                topic.count = writer.flushed_counts.get(topic.channel_id, 0)
            self.start_time, self.end_time = writer.flushed_times or (None, None)
            info = self.metadata()
            writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                info, sort_keys=False)})
            writer.finish()
            self._stream.close()
            write_metadata_file(self.folder, info)
            kept = f'closed with the {writer.flushed_messages} messages written before it'
        except OSError:
            if self._stream.fd is not None:
                _cut(self._stream.fd, writer.flushed_end)
            kept = (f'left unfinished with {writer.flushed_messages} messages: '
                    f'{recover_hint(self.folder)}')
        finally:
            self._stream.close()
            writer.close_index()
            self.closed = True
        self.error = f'{self.path}: write failed ({_reason(error)}); the bag is {kept}'
        return BagWriteError(self.error)


def _reason(error):
    """Return the words of an OSError without its number and file: "No space left on device"."""
    return error.strerror or str(error) or type(error).__name__


def recover_hint(folder):
    """Return the words that point at ``cfc-bag recover`` for the bag folder ``folder``."""
    return f'"scripts/cfc-bag recover {folder}" salvages what it holds into a new bag'


def bag_metadata(file_name, topics, start_time, end_time, custom_data=None):
    """Return rosbag2's version-9 ``rosbag2_bagfile_information`` mapping."""
    start = start_time or 0
    duration = (end_time - start_time) if start_time is not None else 0
    count = sum(topic.count for topic in topics)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': topic.name,
                'type': topic.type_name,
                'serialization_format': 'cdr',
                'offered_qos_profiles': topic.offered_qos,
                'type_description_hash': topic.type_hash,
            },
            'message_count': topic.count,
        } for topic in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name,
                   'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration},
                   'message_count': count}],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': 'jazzy',
    }


def write_metadata_file(folder, info):
    """Write ``metadata.yaml`` atomically (a reader never sees half a file)."""
    path = os.path.join(folder, 'metadata.yaml')
    temporary = path + '.tmp'
    try:
        with open(temporary, 'w') as handle:
            yaml.safe_dump({'rosbag2_bagfile_information': info}, handle, sort_keys=False)
        os.replace(temporary, path)
    except OSError:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise


# -- reading ---------------------------------------------------------------------------

Bag = namedtuple('Bag', 'folder files info counts')
Bag.__doc__ = """A checked bag: its folder, MCAP files, metadata mapping, {topic: count}."""


def mcap_files(folder):
    """Return the paths of the ``.mcap`` files of the bag folder ``folder``, in order."""
    folder = str(folder)
    if not os.path.isdir(folder):
        raise BagError(f'{folder}: ' + ('not a bag folder (a file)' if os.path.exists(folder)
                                        else 'no such bag folder'))
    files = sorted(name for name in os.listdir(folder) if name.endswith('.mcap'))
    if not files:
        raise BagError(f'{folder}: not a bag (no .mcap file in it)')
    return [os.path.join(folder, name) for name in files]


def _check_mcap(path, whole=True):
    """Refuse a file that is not MCAP (its start) or, with ``whole``, has no end."""
    try:
        size = os.path.getsize(path)
        with open(path, 'rb') as handle:
            head = handle.read(len(MCAP_MAGIC))
            handle.seek(max(0, size - len(MCAP_MAGIC)))
            tail = handle.read()
    except OSError as error:
        raise BagError(f'{path}: cannot be read ({_reason(error)})') from error
    if size == 0:
        raise BagError(f'{path}: empty (0 bytes), not an MCAP file')
    if head != MCAP_MAGIC:
        if head.startswith(b'SQLite f'):
            what = "a SQLite database (rosbag2's sqlite3 storage?)"
        elif head.startswith(b'#ROSBAG'):
            what = 'a ROS 1 bag'
        else:
            what = 'it does not start with the MCAP magic'
        raise BagError(f'{path}: not an MCAP file ({what})')
    if whole and (size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC):
        raise BagError(f'{path}: truncated (no MCAP footer at its end: its writer did not '
                       f'finish); {recover_hint(os.path.dirname(path))}')


def check_bag(folder):
    """
    Return the `Bag` in ``folder`` if it is a complete rosbag2 MCAP bag; else raise BagError.

    Every MCAP file starts and ends with the MCAP magic and has a readable summary;
    ``metadata.yaml`` is rosbag2's, for storage ``mcap``, and names files that are there.
    """
    folder = str(folder)
    files = mcap_files(folder)
    for path in files:
        _check_mcap(path)
    info = _read_metadata(folder)
    counts = {}
    for path in files:
        try:
            with open(path, 'rb') as handle:
                summary = make_reader(handle).get_summary()
        except (McapError, ValueError, EOFError, struct.error, OSError) as error:
            raise BagError(f'{path}: unreadable summary ({_one_line(error)}); '
                           f'{recover_hint(folder)}') from error
        if summary is None or summary.statistics is None:
            raise BagError(f'{path}: no summary (index) at its end; {recover_hint(folder)}')
        for channel_id, count in summary.statistics.channel_message_counts.items():
            channel = summary.channels.get(channel_id)
            if channel is None:
                raise BagError(f'{path}: unreadable summary (counts for channel {channel_id}, '
                               f'which it does not define); {recover_hint(folder)}')
            counts[channel.topic] = counts.get(channel.topic, 0) + count
    return Bag(folder, files, info, counts)


# libyaml's loader where PyYAML has it (its wheels do): a long run's metadata.yaml, its
# QoS texts above all, takes the pure-Python loader a third of a second.
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _read_metadata(folder):
    path = os.path.join(folder, 'metadata.yaml')
    if not os.path.isfile(path):
        raise BagError(f'{folder}: no metadata.yaml (an unfinished bag: was its recorder '
                       f'killed?); {recover_hint(folder)}')
    try:
        with open(path) as handle:
            document = yaml.load(handle, Loader=_YAML_LOADER)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f'line {mark.line + 1}: ' if mark is not None else ''
        raise BagError(f'{path}: malformed YAML ({where}'
                       f'{getattr(error, "problem", None) or _one_line(error)})') from error
    except (OSError, UnicodeDecodeError) as error:
        raise BagError(f'{path}: cannot be read ({_one_line(error)})') from error
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: not a rosbag2 metadata file (no rosbag2_bagfile_information)')
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagError(f'{path}: storage_identifier is {storage!r}, not mcap')
    names = info.get('relative_file_paths')
    topics = info.get('topics_with_message_count')
    if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
        raise BagError(f'{path}: relative_file_paths is not a list of file names')
    for name in names:
        if not os.path.isfile(os.path.join(folder, name)):
            raise BagError(f'{path}: names {name}, which is not in {folder}')
    if not isinstance(topics, list) or not all(
            isinstance(t, dict) and isinstance(t.get('topic_metadata'), dict)
            and {'name', 'type'} <= set(t['topic_metadata']) for t in topics):
        raise BagError(f'{path}: topics_with_message_count is not a list of topics')
    for key, field in (('duration', 'nanoseconds'), ('message_count', None)):
        value = info.get(key)
        if field is not None:
            value = value.get(field) if isinstance(value, dict) else None
        if not isinstance(value, int) or isinstance(value, bool):
            raise BagError(f'{path}: {key} is not a number of {field or "messages"}')
    return info


def _one_line(error):
    return ' '.join(str(error).split()) or type(error).__name__


def topic_types(bag):
    """Return {topic: type name} of a checked `Bag`, every topic its metadata.yaml lists."""
    return {t['topic_metadata']['name']: t['topic_metadata']['type']
            for t in bag.info['topics_with_message_count']}


def bag_messages(bag, wanted):
    """
    Yield (topic, type name, log time [ns], CDR bytes, definition) of a checked `Bag`.

    Only the channels for which ``wanted(topic, type name)`` is true, file by file, each
    in the order written (chunk after chunk: the order received); the definition is the
    schema's (``ros2msg`` text, for `Decoder`). Reads the MCAP files alone: rosbags' own
    reader parses every channel's QoS (a YAML text) and every type definition in the bag
    on opening it. The summary comes from mcap's reader; the chunks are read here
    (`_chunk_messages`), which skips the records of channels not wanted without making
    an object of each, several times faster than mcap's reader over a whole bag.
    """
    for path in bag.files:
        try:
            with open(path, 'rb') as handle:
                summary = make_reader(handle).get_summary()
                channels = {}
                for channel_id, channel in summary.channels.items():
                    schema = summary.schemas.get(channel.schema_id)
                    if schema is not None and wanted(channel.topic, schema.name):
                        channels[channel_id] = (channel.topic, schema.name, schema.data)
                if not channels:
                    continue
                chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
                for chunk in chunks:
                    indexed = chunk.message_index_offsets
                    if indexed and not channels.keys() & indexed.keys():
                        continue  # its message indexes say: no message of a wanted channel
                    handle.seek(chunk.chunk_start_offset)
                    for channel_id, log_time, data in _chunk_messages(
                            handle.read(chunk.chunk_length), channels):
                        topic, type_name, definition = channels[channel_id]
                        yield topic, type_name, log_time, data, definition
        except _CORRUPT as error:
            # A sound summary over data that is not: a corrupt chunk, a wrong length.
            raise BagError(f'{path}: unreadable ({type(error).__name__}: '
                           f'{_one_line(error)}); {recover_hint(bag.folder)}') from error


_U64 = struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, crc, compression
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct('<BQ')  # opcode, length


def _chunk_messages(record, channels):
    """
    Yield (channel id, log time, data) of the messages of ``channels`` in a Chunk record.

    ``record`` is the whole record (opcode, length, content: MCAP's chunk layout). The
    records are decompressed (zstd, lz4 or none) and their CRC checked when it is set;
    a record that is not a chunk, a CRC that does not match, a compression unknown here
    or a record running past the chunk's end raises McapError.
    """
    opcode, length = _RECORD_HEAD.unpack_from(record, 0)
    if opcode != Opcode.CHUNK or 9 + length > len(record):
        raise McapError(f'not a whole chunk record at its index (opcode {opcode:#x})')
    _, _, size, crc, name_length = _CHUNK_HEAD.unpack_from(record, 9)
    offset = 9 + _CHUNK_HEAD.size
    compression = bytes(record[offset:offset + name_length]).decode()
    offset += name_length
    records_length = _U64.unpack_from(record, offset)[0]
    compressed = record[offset + 8:offset + 8 + records_length]
    if compression == 'zstd':
        data = zstandard.ZstdDecompressor().decompress(compressed, max_output_size=size)
    elif compression == 'lz4':
        import lz4.frame  # the mcap package's dependency, for bags written by others
        data = lz4.frame.decompress(compressed)
    elif compression == '':
        data = bytes(compressed)
    else:
        raise McapError(f'chunk compression {compression!r} is not known here')
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise McapError('chunk records do not match their size or CRC')
    offset, end = 0, len(data)
    message = Opcode.MESSAGE
    head = _MESSAGE_HEAD.unpack_from
    while offset < end:
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        start, offset = offset + 9, offset + 9 + length
        if offset > end:
            raise McapError('a record runs past the end of its chunk')
        if opcode == message:
            channel_id, _, log_time, _ = head(data, start)
            if channel_id in channels:
                yield channel_id, log_time, data[start + 22:offset]


# What mcap's reader raises on records that are not what their summary says (it
# decompresses with zstandard and lz4, and parses with struct).
_CORRUPT = (McapError, EOFError, struct.error, ValueError, OverflowError, IndexError,
            KeyError, zstandard.ZstdError, RuntimeError)


class Decoder:
    """
    CDR bytes to messages (rosbags' deserializer), by definitions stored in the bag.

    Each type's definition (its schema's ``ros2msg`` text, its dependencies' with it) is
    parsed once, the first time a message of it is decoded.
    """

    def __init__(self):
        self.typestore = get_typestore(Stores.EMPTY)
        self.known = set()

    def __call__(self, type_name, definition, data):
        """Return the message of ``type_name`` in ``data`` (``definition``: its schema's)."""
        if type_name not in self.known:
            self.typestore.register(get_types_from_msg(definition.decode(), type_name))
            self.known.add(type_name)
        return self.typestore.deserialize_cdr(data, type_name)


def read_summary(folder):
    """Return {topic: message count} of a complete bag, from its MCAP summary."""
    return check_bag(folder).counts


def recover_bag(source, destination=None):
    """
    Make a new, complete bag in ``destination`` of what the bag folder ``source`` holds.

    For the MCAP file a killed recorder leaves (no summary, no footer, no
    ``metadata.yaml``): each file is read as a stream up to its last whole record, and
    every message is written into a new, indexed bag with its ``metadata.yaml`` (the
    QoS, type hash and definition of each topic from the file's channels and schemas).
    ``source`` is never changed. ``destination`` (default ``SOURCE-recovered``) must not
    exist; a file that is not MCAP is refused (`BagError`). A write that fails raises
    `BagWriteError`, the new bag closed with what it got.

    Returns
    -------
    dict
        The new bag's metadata (``message_count``, ...).

    """
    source = os.path.abspath(str(source))
    files = mcap_files(source)
    for path in files:
        _check_mcap(path, whole=False)
    destination = os.path.abspath(str(destination) if destination else source + '-recovered')
    real, real_source = os.path.realpath(destination), os.path.realpath(source)
    if real == real_source or real.startswith(real_source + os.sep):
        raise BagError(f'{destination}: recovering into the bag it reads; give recover a '
                       f'new folder beside it')
    if os.path.lexists(destination):
        raise BagError(f'{destination}: already exists; recover writes a new bag (give it '
                       f'another output folder)')
    writer = BagWriter(destination, flush_period=1e9, chunk_size=1024 * 1024)
    try:
        for path in files:
            _copy_messages(path, writer)
    except BagWriteError:
        raise
    except BaseException:
        writer.close()
        raise
    writer.close()
    return writer.metadata()


def _copy_messages(path, writer):
    """Write every message of the MCAP file ``path`` up to its first bad record."""
    schemas, channels, topics = {}, {}, {}
    with open(path, 'rb') as handle:
        reader = StreamReader(handle, validate_crcs=True,
                              record_size_limit=max(os.path.getsize(path), 1))
        try:
            for record in reader.records:
                if isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    if topic is None:
                        channel = channels.get(record.channel_id)
                        schema = schemas.get(channel.schema_id) if channel else None
                        if schema is None:
                            continue  # a message of no known channel or type
                        offered = yaml.safe_load(
                            channel.metadata.get('offered_qos_profiles', '[]'))
                        topic = topics[record.channel_id] = writer.add_topic(
                            channel.topic, schema.name, offered or [],
                            channel.metadata.get('topic_type_hash', ''),
                            definition=schema.data.decode())
                    writer.write(topic, record.data, record.log_time, record.publish_time)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata) and record.name == 'rosbag2':
                    info = yaml.safe_load(record.metadata.get('serialized_metadata', ''))
                    if isinstance(info, dict) and isinstance(info.get('custom_data'), dict):
                        writer.custom_data.update(info['custom_data'])
        except BagWriteError:
            raise
        except Exception:  # noqa: B902 (a torn or corrupt record: everything before it is kept)
            pass
