"""
Writing bags the way rosbag2 (Jazzy, MCAP storage) writes them.

A bag is a folder ``<bag>/`` holding ``<bag>_0.mcap`` and ``metadata.yaml``
(``rosbag2_bagfile_information``, version 9). The MCAP file has profile ``ros2``; one
schema per type (``pkg/msg/Type``, encoding ``ros2msg``, the complete definition); one
channel per topic (encoding ``cdr``, metadata ``offered_qos_profiles`` and
``topic_type_hash``); messages as received, ``log_time`` the receive time and
``publish_time`` the source time; a metadata record ``rosbag2`` holding the bag's
metadata. The writer flushes a chunk at least every ``flush_period`` seconds, so a writer
killed with SIGKILL loses at most that much; `recover_bag` turns such a file into a
complete bag.
"""

import os
import struct
import tempfile
import time

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader, NonSeekingReader
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer
import yaml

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
        self._file = tempfile.TemporaryFile(dir=folder)
        self._builder = RecordBuilder()
        self.count = 0

    def append(self, chunk_index):
        chunk_index.write(self._builder)
        self._file.write(self._builder.end())
        self.count += 1

    def __len__(self):
        return self.count

    def __iter__(self):
        self._file.seek(0)
        data = self._file.read()
        self._file.seek(0, os.SEEK_END)
        if data:
            yield _RawRecord(data)

    def close(self):
        self._file.close()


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
    """

    def __init__(self, stream, index_folder=None, **kwargs):
        super().__init__(stream, **kwargs)
        self.spilled_index = None
        if index_folder is not None:
            self.spilled_index = self._Writer__chunk_indices = _SpilledChunkIndex(index_folder)

    def finish(self):
        super().finish()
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

    """

    def __init__(self, folder, flush_period=0.25, chunk_size=256 * 1024):
        self.folder = os.path.abspath(folder)
        os.makedirs(self.folder, exist_ok=True)
        if os.listdir(self.folder):
            raise ValueError(f'{self.folder}: bag folder is not empty')
        name = os.path.basename(self.folder)
        self.file_name = f'{name}_0.mcap'
        self.path = os.path.join(self.folder, self.file_name)
        self._stream = open(self.path, 'xb')
        self._writer = _FastWriter(self._stream, index_folder=self.folder,
                                   chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library=LIBRARY)
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self._pending = False  # messages written since the last flush
        self._schemas = {}
        self.topics = {}
        self.start_time = None
        self.end_time = None
        self.closed = False
        self.custom_data = {}

    def add_topic(self, name, type_name, offered_qos, type_hash):
        """Register a topic (once); ``offered_qos`` is a list of `qos_to_dict` mappings."""
        if name in self.topics:
            return self.topics[name]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=full_definition(type_name).encode())
        channel_id = self._writer.register_channel(
            topic=name, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': yaml.safe_dump(offered_qos, sort_keys=False),
                      'topic_type_hash': type_hash})
        topic = Topic(name, type_name, offered_qos, type_hash, channel_id)
        self.topics[name] = topic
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
        self._writer.add_messages(messages, first_log, last_log)
        self._pending = True
        if self.start_time is None or first_log < self.start_time:
            self.start_time = first_log
        if self.end_time is None or last_log > self.end_time:
            self.end_time = last_log
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self):
        """Write the open chunk to the file now."""
        self._writer.flush()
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

    def metadata(self):
        """Return the ``rosbag2_bagfile_information`` mapping of what was written."""
        return bag_metadata(self.file_name, self.topics.values(), self.start_time,
                            self.end_time, self.custom_data)

    def close(self):
        """Finish the MCAP file (summary, footer) and write ``metadata.yaml``."""
        if self.closed:
            return
        info = self.metadata()
        self._writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            info, sort_keys=False)})
        self._writer.finish()
        self._stream.close()
        write_metadata_file(self.folder, info)
        self.closed = True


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
    with open(temporary, 'w') as handle:
        yaml.safe_dump({'rosbag2_bagfile_information': info}, handle, sort_keys=False)
    os.replace(temporary, path)


def recover_bag(folder):
    """
    Make a complete bag from the MCAP file a killed recorder left behind.

    Reads the file as a stream (which needs no footer) up to the last complete record,
    writes every message into a new, indexed MCAP file, replaces the old one and writes
    ``metadata.yaml``. The QoS and type hash come from the channels' metadata.

    Returns
    -------
    dict
        The new bag metadata.

    """
    folder = os.path.abspath(folder)
    files = sorted(name for name in os.listdir(folder) if name.endswith('.mcap'))
    if not files:
        raise ValueError(f'{folder}: no .mcap file to recover')
    source = os.path.join(folder, files[0])
    temporary = os.path.join(folder, '.recovering')
    os.makedirs(temporary, exist_ok=False)
    recovered = os.path.join(temporary, os.path.basename(folder))
    writer = BagWriter(recovered, flush_period=1e9, chunk_size=1024 * 1024)
    writer.file_name = files[0]
    channels = {}
    with open(source, 'rb') as handle:
        reader = NonSeekingReader(handle, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic = channels.get(channel.id)
                if topic is None:
                    offered = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '[]'))
                    topic = writer.add_topic(channel.topic, schema.name, offered or [],
                                             channel.metadata.get('topic_type_hash', ''))
                    channels[channel.id] = topic
                writer.write(topic, message.data, message.log_time, message.publish_time)
        except Exception:  # noqa: B902 (the truncated tail: everything before it is kept)
            pass
    writer.close()
    os.replace(writer.path, os.path.join(folder, files[0]))
    info = writer.metadata()
    write_metadata_file(folder, info)
    for name in os.listdir(recovered):
        os.remove(os.path.join(recovered, name))
    os.rmdir(recovered)
    os.rmdir(temporary)
    return info


def read_summary(folder):
    """Return {topic: message count} of a complete bag, from its MCAP summary."""
    files = sorted(name for name in os.listdir(folder) if name.endswith('.mcap'))
    counts = {}
    for name in files:
        with open(os.path.join(folder, name), 'rb') as handle:
            summary = make_reader(handle).get_summary()
            for channel_id, count in summary.statistics.channel_message_counts.items():
                topic = summary.channels[channel_id].topic
                counts[topic] = counts.get(topic, 0) + count
    return counts
