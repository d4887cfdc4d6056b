"""
The bag written by a process of its own (`cfc_bag.forked_writer`) and decoded as it is written.

Each case runs in a process of its own (no other thread: a `ForkedBagWriter` is forked
only then) and writes the reference run's messages again, batch by batch as the direct
engine wrote them (one batch per log time).
"""

import signal
import subprocess
import sys
import time

from cfc_analysis.analysis import read_run, RunData, RunTap
from cfc_bag.bag import bag_messages, check_bag, Topic
import numpy as np
import pytest

# What every case's program starts with: the reference bag's topics and batches.
PROLOGUE = """
import errno, os, signal, sys, threading, time
from cfc_bag import bag as bag_module
from cfc_bag.bag import (BagWriteError, BagWriter, bag_messages, check_bag, read_summary,
                         topic_types)
from cfc_bag.forked_writer import ForkedBagWriter, start_bag_writer
source, top = check_bag(sys.argv[1]), sys.argv[2]
topics = {name: (type_name, [{'history': 'keep_last', 'depth': 1}], 'RIHS01_' + '0' * 64)
          for name, type_name in topic_types(source).items()}
batches = []  # (log time, [(topic, data)])
for topic, _, log_time, data, _ in bag_messages(source, lambda topic, type_name: True):
    if not batches or batches[-1][0] != log_time:
        batches.append((log_time, []))
    batches[-1][1].append((topic, data))
MESSAGES = sum(len(batch) for _, batch in batches)

def write(writer, batches, flush_every=None):
    handles = {name: writer.add_topic(name, *topics[name]) for name in topics}
    for k, (log_time, batch) in enumerate(batches):
        writer.write_batch([(handles[topic], data) for topic, data in batch], log_time,
                           log_time)
        if flush_every and k % flush_every == flush_every - 1:
            writer.flush()
    return writer
"""


def run_case(program, reference, tmp_path, expect=0):
    _, run = reference
    result = subprocess.run([sys.executable, '-c', PROLOGUE + program, str(run / 'bag'),
                             str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == expect, result.stdout[-2000:] + result.stderr[-3000:]
    return result.stdout


@pytest.mark.system  # the reference run
def test_the_same_bag_byte_for_byte_and_every_message_tapped(reference, tmp_path):
    out = run_case("""
class Tap:
    def __init__(self):
        self.seen, self.names = [], {}
    def topic(self, topic, definition):
        assert definition == bag_module.full_definition(topic.type_name).encode()
        self.names[topic.channel_id] = topic.name
    def batch(self, messages, log_time):
        self.seen += [(self.names[t.channel_id], log_time, data) for t, data in messages]
    def finish(self):
        return self.seen
# chunks cut by size and by the flushes alone (no flush period): the same cuts in both
# (folders whose names are as long: the same offsets)
here = write(BagWriter(top + '/bagA', flush_period=1e9, chunk_size=64 * 1024), batches, 50)
here.close()
forked = ForkedBagWriter(top + '/bagB', flush_period=1e9, chunk_size=64 * 1024, tap=Tap())
assert forked.pid and forked.pid != os.getpid()
seen = write(forked, batches, 50).close()
assert forked.pid is None  # reaped
assert seen == [(t, log_time, d) for log_time, batch in batches for t, d in batch]
for name in ('{}_0.mcap', 'metadata.yaml'):
    a = open(f'{top}/bagA/' + name.format('bagA'), 'rb').read()
    b = open(f'{top}/bagB/' + name.format('bagB'), 'rb').read()
    assert a == b.replace(b'bagB_0.mcap', b'bagA_0.mcap'), name
assert forked.close() is None  # closed: nothing more
try:
    forked.write_batch([], 0, 0)
    raise AssertionError('a closed writer took a batch')
except BagWriteError as error:
    assert str(error) == f'{top}/bagB/bagB_0.mcap: the bag is closed'
print(MESSAGES)
""", reference, tmp_path)
    assert int(out) > 1000


@pytest.mark.system
def test_the_tap_decodes_what_read_run_reads_of_the_finished_bag(reference, tmp_path):
    run_case("""
import pickle
from cfc_analysis.analysis import RunTap
forked = ForkedBagWriter(top + '/bag', tap=RunTap(top + '/bag'))
data = write(forked, batches).close()
pickle.dump(data, open(top + '/tapped.pickle', 'wb'))
""", reference, tmp_path)
    import pickle
    tapped = pickle.loads((tmp_path / 'tapped.pickle').read_bytes())
    assert_same_run(tapped, read_run(str(tmp_path / 'bag')))
    assert_same_run(tapped, read_run(str(reference[1] / 'bag')))


@pytest.mark.system
def test_a_run_tap_fed_a_bag_gives_read_run(reference):
    """`RunTap` in this process, fed the reference bag as its writer would: `read_run`."""
    folder = str(reference[1] / 'bag')
    bag = check_bag(folder)
    tap = RunTap(folder)
    topics = {}
    for channel_id, (name, type_name) in enumerate(
            {t['topic_metadata']['name']: t['topic_metadata']['type']
             for t in bag.info['topics_with_message_count']}.items()):
        topics[name] = Topic(name, type_name, [], '', channel_id)
    definitions = {}
    batches = []
    for topic, type_name, log_time, data, definition in bag_messages(bag, lambda *_: True):
        definitions.setdefault(topic, definition)
        if not batches or batches[-1][0] != log_time:
            batches.append((log_time, []))
        batches[-1][1].append((topics[topic], data))
        topics[topic].count += 1
    for name, topic in topics.items():
        tap.topic(topic, definitions.get(name, b''))
    for log_time, batch in batches:
        tap.batch(batch, log_time)
    assert len(batches) > 100 and max(len(b) for _, b in batches) > 10
    assert_same_run(tap.finish(), read_run(folder))


def assert_same_run(a, b):
    """Every field of two `RunData` equal: arrays of the same shape, type and values."""
    def same(x, y, path):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            assert (x.shape, x.dtype) == (y.shape, y.dtype), path
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == 'f'), path
        elif isinstance(x, dict):
            assert list(x) == list(y), path
            for key in x:
                same(x[key], y[key], f'{path}.{key}')
        elif isinstance(x, (list, tuple)):
            assert type(x) is type(y) and len(x) == len(y), path
            for k, (p, q) in enumerate(zip(x, y)):
                same(p, q, f'{path}[{k}]')
        else:
            assert x == y, (path, x, y)
    assert isinstance(a, RunData)
    for name in RunData.__dataclass_fields__:
        same(getattr(a, name), getattr(b, name), name)


@pytest.mark.system
def test_a_failed_write_closes_the_bag_as_bag_writer_does_and_says_when(reference, tmp_path):
    out = run_case("""
original = bag_module._FileStream.write
chunks = []
def failing(self, data):  # the third chunk fails (after half of it is written)
    if bytes(data[:1]) == b'\\x06':
        chunks.append(1)
        if len(chunks) == 3:
            original(self, bytes(data[:len(data) // 2]))
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return original(self, data)
bag_module._FileStream.write = failing
messages = {}
for name, writer in (('here', BagWriter(top + '/here', flush_period=1e9)),
                     ('forked', ForkedBagWriter(top + '/forked', flush_period=1e9))):
    chunks.clear()
    try:
        write(writer, batches, 20)
        writer.close()
        raise AssertionError('no failure')
    except BagWriteError as raised:
        error = raised
        messages[name] = str(error).replace(name, 'X')
        if name == 'forked':
            assert writer.failed_at in [log_time for log_time, _ in batches], writer.failed_at
            try:  # every later call says so
                writer.write_batch([], 0, 0)
                raise AssertionError('a failed writer took a batch')
            except BagWriteError as again:
                assert str(again) == str(error)
            writer.close()  # nothing more
    assert writer.error == str(error)
assert messages['here'] == messages['forked'], messages
assert 'write failed (No space left on device); the bag is closed with the' in messages['here']
assert read_summary(top + '/here') == read_summary(top + '/forked')
print(sum(read_summary(top + '/forked').values()))
""", reference, tmp_path)
    assert int(out) > 0


@pytest.mark.system
def test_a_run_killed_leaves_its_bag_closed_by_the_writer(reference, tmp_path):
    out = run_case("""
writer = ForkedBagWriter(top + '/bag', flush_period=1e9)
write(writer, batches[:200])
writer.flush()  # handed over and taken: in the bag, whatever happens to this process
print(sum(len(batch) for _, batch in batches[:200]), flush=True)
write(writer, batches[200:210])  # less than a hand-over: still here, lost
os.kill(os.getpid(), signal.SIGKILL)
""", reference, tmp_path, expect=-signal.SIGKILL)
    # The writer (not this process's child) closes the bag when its pipe ends: it writes
    # metadata.yaml last, at once.
    metadata = tmp_path / 'bag' / 'metadata.yaml'
    deadline = time.monotonic() + 60
    while not metadata.exists():
        assert time.monotonic() < deadline, 'the bag was not closed'
        time.sleep(0.05)
    bag = check_bag(str(tmp_path / 'bag'))
    assert sum(bag.counts.values()) == int(out)
    assert len(read_run(str(tmp_path / 'bag')).poses['leader']) > 10


@pytest.mark.system
def test_a_writer_killed_is_one_line_and_its_bag_recoverable(reference, tmp_path):
    out = run_case("""
from cfc_bag.bag import recover_bag
writer = ForkedBagWriter(top + '/bag', flush_period=1e9)
write(writer, batches[:200])
writer.flush()
flushed = sum(len(batch) for _, batch in batches[:200])
os.kill(writer.pid, signal.SIGKILL)
try:
    write(writer, batches[200:])
    writer.close()
    raise AssertionError('no error')
except BagWriteError as error:
    assert str(error) == (f'{top}/bag/bag_0.mcap: the bag writer process ended (killed by '
                          f'SIGKILL); the bag is left unfinished: "scripts/cfc-bag recover '
                          f'{top}/bag" salvages what it holds into a new bag'), str(error)
assert writer.pid is None  # reaped
info = recover_bag(top + '/bag')
assert info['message_count'] == flushed, (info['message_count'], flushed)
print('ok')
""", reference, tmp_path)
    assert out.strip() == 'ok'


@pytest.mark.system
def test_what_cannot_start_is_bag_writers_error_and_leaves_no_process(reference, tmp_path):
    out = run_case("""
os.makedirs(top + '/full')
open(top + '/full/x', 'w').close()
for folder, patch, expected in (
        (top + '/full', None, (ValueError, f'{top}/full: bag folder is not empty')),
        (top + '/bag', 'refused', (BagWriteError, 'cannot start (a test)'))):
    if patch:
        def refuse(self, *args, **kwargs):
            raise BagWriteError('cannot start (a test)')
        original, BagWriter.__init__ = BagWriter.__init__, refuse
    try:
        ForkedBagWriter(folder)
        raise AssertionError('started')
    except Exception as error:
        assert (type(error), str(error)) == expected, error
    if patch:
        BagWriter.__init__ = original
    try:
        os.waitpid(-1, os.WNOHANG)
        raise AssertionError('a child is left')
    except ChildProcessError:
        pass

# a topic the bag refuses: what BagWriter.add_topic raises, at the next write
try:
    BagWriter(top + '/refused_here').add_topic('/a', 'no_pkg/msg/Nothing', [], 'RIHS01_')
    raise AssertionError('taken')
except Exception as error:
    expected = (type(error), str(error))
writer = ForkedBagWriter(top + '/refused')
handle = writer.add_topic('/a', 'no_pkg/msg/Nothing', [], 'RIHS01_')  # not waited for
try:
    writer.write_batch([(handle, b'x')], 1, 1)
    raise AssertionError('written')
except Exception as error:
    assert (type(error), str(error)) == expected, (error, expected)
writer.close()

# a tap that raises is dropped: the bag is written all the same
class Broken:
    def topic(self, topic, definition):
        pass
    def batch(self, messages, log_time):
        raise ZeroDivisionError
    def finish(self):
        return 'never'
assert write(ForkedBagWriter(top + '/broken', tap=Broken()), batches).close() is None
assert sum(read_summary(top + '/broken').values()) == MESSAGES

# beside another thread: the plain writer
stop = threading.Event()
thread = threading.Thread(target=stop.wait)
thread.start()
assert type(start_bag_writer(top + '/threads')) is BagWriter
stop.set()
thread.join()
writer = start_bag_writer(top + '/alone')
assert type(writer) is ForkedBagWriter
writer.close()
print('ok')
""", reference, tmp_path)
    assert out.strip() == 'ok'
