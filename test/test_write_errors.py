"""
Write errors: a full disk, or any failing write, ends a recording with the bag closed.

The bag writer (`cfc_bag.bag.BagWriter`), the recorder (``cfc-record``) and the direct
engine (``cfc-run --engine direct``) each get a write that fails: on a small tmpfs that
fills up (mounted here, skipped where mount is not permitted), and as an injected
``OSError`` (the bag file's writes patched in this process), which works anywhere. Each
time: one line says so (no traceback), the exit code is 1, the bag opens with exactly
what reached the file before the failure (or the message names the ``cfc-bag recover``
command), and a run's ``run.json`` says ``failed`` with the reason.
"""

import errno
import json
import os
import signal
import subprocess
import sys
import threading
import time

from cfc_analysis.analysis import read_run
from cfc_bag import bag as bag_module
from cfc_bag import forked_writer
from cfc_bag.bag import (BagError, BagWriteError, BagWriter, check_bag, qos_to_dict,
                         read_summary, recover_bag)
from cfc_bag.msgdefs import type_hash
from cfc_bringup.bag_main import main as bag_main
from cfc_bringup.direct import DirectRun
from cfc_bringup.experiment import load_experiment
from cfc_bringup.record_main import main as record_main
from cfc_msgs.msg import FormationForce
from helpers.cli import call_main
from helpers.ros_messages import fill_sample
from mcap.opcode import Opcode
import pytest
import rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import String

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRAIGHT = os.path.join(TOP, 'config', 'experiments', 'wedge3_straight.yaml')
TOPIC = '/f1/formation_force'
FORCE = 'cfc_msgs/msg/FormationForce'
NO_SPACE = os.strerror(errno.ENOSPC)


def fail_writes(monkeypatch, should_fail):
    """
    Make the bag files' writes fail as a full disk does where ``should_fail(data)`` is true.

    The failing write first writes half of its bytes (a disk fills in the middle of a
    write), then raises ENOSPC. ``data[0]`` is the record's opcode (mcap's Writer writes a
    chunk, its message indices, the summary in writes of their own).
    """
    original = bag_module._FileStream.write

    def write(self, data):
        if should_fail(bytes(data[:1])):
            original(self, bytes(data[:len(data) // 2]))
            raise OSError(errno.ENOSPC, NO_SPACE)
        return original(self, data)
    monkeypatch.setattr(bag_module._FileStream, 'write', write)


def on_chunk(number, once=True):
    """Return a `fail_writes` rule: fail the ``number``-th chunk (and, unless once, all after)."""
    chunks = []

    def should_fail(head):
        if head == bytes([Opcode.CHUNK]):
            chunks.append(head)
        if len(chunks) < number:
            return False
        return len(chunks) == number and head == bytes([Opcode.CHUNK]) if once else True
    return should_fail


def sample_writer(folder, count, flush_period=0.0):
    """Write ``count`` messages, each its own chunk (flush period 0); return the writer."""
    writer = BagWriter(str(folder), flush_period=flush_period)
    topic = writer.add_topic(TOPIC, FORCE, [qos_to_dict(QoSProfile(depth=10))],
                             type_hash(FORCE))
    for index in range(count):
        writer.write(topic, payload(index), 1_000 + index, 500 + index)
    return writer, topic


def payload(index):
    return serialize_message(fill_sample(FormationForce(), index + 1))


def vehicles_of(folder):
    with AnyReader([folder]) as reader:
        return [reader.deserialize(raw, c.msgtype).vehicle for c, _, raw in reader.messages()]


# -- the bag writer ----------------------------------------------------------------------

def test_a_failed_write_closes_the_bag_with_the_chunks_written_before_it(tmp_path, monkeypatch):
    folder = tmp_path / 'bag'
    writer, topic = sample_writer(folder, 10)
    # The reserve and the chunk index wait in files with no name: the folder shows the bag.
    assert os.listdir(folder) == ['bag_0.mcap']
    fail_writes(monkeypatch, on_chunk(1))
    with pytest.raises(BagWriteError) as raised:
        writer.write(topic, payload(10), 2_000, 2_000)
    message = str(raised.value)
    assert len(message.splitlines()) == 1
    assert message == (f'{folder}/bag_0.mcap: write failed ({NO_SPACE}); the bag is closed '
                       f'with the 10 messages written before it')
    monkeypatch.undo()
    assert read_summary(str(folder)) == {TOPIC: 10}
    assert sorted(os.listdir(folder)) == ['bag_0.mcap', 'metadata.yaml']
    assert check_bag(str(folder)).info['message_count'] == 10
    assert vehicles_of(folder) == [fill_sample(FormationForce(), k + 1).vehicle
                                   for k in range(10)]
    # Closed: every later write says the same, closing again does nothing.
    with pytest.raises(BagWriteError, match='closed with the 10 messages'):
        writer.write(topic, payload(11), 3_000, 3_000)
    writer.close()


def test_messages_not_yet_flushed_are_lost_and_counted_out(tmp_path, monkeypatch):
    folder = tmp_path / 'bag'
    writer, topic = sample_writer(folder, 10)
    writer.flush_period = 1e9  # two more that stay in memory
    writer.write(topic, payload(10), 2_000, 2_000)
    writer.write(topic, payload(11), 2_001, 2_001)
    fail_writes(monkeypatch, on_chunk(1))  # closing writes them: that fails
    with pytest.raises(BagWriteError, match='closed with the 10 messages written before it'):
        writer.close()
    monkeypatch.undo()
    assert read_summary(str(folder)) == {TOPIC: 10}
    info = check_bag(str(folder)).info
    assert info['message_count'] == 10
    assert info['duration']['nanoseconds'] == 9  # log times 1000 to 1009


def test_a_disk_that_stays_full_leaves_the_recover_command(tmp_path, monkeypatch):
    folder = tmp_path / 'bag'
    writer, topic = sample_writer(folder, 10)
    fail_writes(monkeypatch, on_chunk(1, once=False))  # the summary does not fit either
    with pytest.raises(BagWriteError) as raised:
        writer.write(topic, payload(10), 2_000, 2_000)
    assert str(raised.value) == (
        f'{folder}/bag_0.mcap: write failed ({NO_SPACE}); the bag is left unfinished with '
        f'10 messages: "scripts/cfc-bag recover {folder}" salvages what it holds into a '
        f'new bag')
    monkeypatch.undo()
    assert os.listdir(folder) == ['bag_0.mcap']
    with pytest.raises(BagError, match='truncated'):
        check_bag(str(folder))
    assert recover_bag(str(folder), str(tmp_path / 'saved'))['message_count'] == 10
    assert read_summary(str(tmp_path / 'saved')) == {TOPIC: 10}


def test_a_bag_that_cannot_start_leaves_nothing(tmp_path, monkeypatch):
    fail_writes(monkeypatch, lambda head: True)
    with pytest.raises(BagWriteError, match=f'cannot start the bag \\({NO_SPACE}\\)'):
        BagWriter(str(tmp_path / 'bag'))
    assert os.listdir(tmp_path / 'bag') == []


# -- on a tmpfs that fills up ------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """Mount a 768 KiB tmpfs for this test; unmount it at its end (skip if not permitted)."""
    mount = tmp_path / 'disk'
    mount.mkdir()
    result = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=768k', 'tmpfs', str(mount)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {result.stderr.strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', str(mount)], check=True)


def test_on_a_full_tmpfs_the_bag_is_closed_with_what_fit(small_disk):
    folder = small_disk / 'bag'
    writer = BagWriter(str(folder), flush_period=0.0)
    topic = writer.add_topic(TOPIC, FORCE, [], type_hash(FORCE))
    written = 0
    with pytest.raises(BagWriteError) as raised:
        while written < 10_000:
            writer.write(topic, os.urandom(8192), written, written)  # a chunk each
            written += 1
    # The write that failed is not in the bag; every one before it is.
    assert 10 < written < 100
    assert str(raised.value) == (f'{folder}/bag_0.mcap: write failed ({NO_SPACE}); the bag '
                                 f'is closed with the {written} messages written before it')
    assert read_summary(str(folder)) == {TOPIC: written}
    assert check_bag(str(folder)).info['message_count'] == written
    with AnyReader([folder]) as reader:
        assert sum(1 for _ in reader.messages()) == written


# The direct engine writes its bag through a process of its own where it can fork one
# (`cfc_bag.forked_writer`: no other thread) and in its own process otherwise; each case
# runs on both. The forked one runs in a process of its own (a pytest worker may have
# threads), the failing writes patched there as here (`fail_writes`).
WRITERS = ['in-process', 'forked']
FORKED_RUN = """
import json, sys
sys.path[:0] = [sys.argv[1]]
from _pytest.monkeypatch import MonkeyPatch
from cfc_bag import forked_writer
import test_write_errors as cases
patch = MonkeyPatch()
rule = sys.argv[3]
if rule == 'full':  # no patch: a small disk
    pass
elif rule == 'refused':
    cases.refuse_start(patch)
else:
    chunk, once = rule.split(':')
    cases.fail_writes(patch, cases.on_chunk(int(chunk), once == 'once'))
assert forked_writer.can_fork()
code, lines = cases.direct_run(sys.argv[2], time_limit=json.loads(sys.argv[4]))
print(json.dumps([code, lines]))
"""


def direct_run(output, writer='in-process', rule=None, monkeypatch=None, time_limit=20.0):
    """
    Run the straight 3-robot experiment into ``output``; return (exit code, log lines).

    ``rule``: the writes that fail, 'CHUNK:once' or 'CHUNK:all' (`on_chunk`), 'refused'
    (`refuse_start`) or 'full' (none: a small disk).
    """
    if writer == 'forked':
        result = subprocess.run(
            [sys.executable, '-c', FORKED_RUN, os.path.dirname(os.path.abspath(__file__)),
             str(output), rule, json.dumps(time_limit)], capture_output=True, text=True,
            timeout=300)
        assert result.returncode == 0, result.stderr[-3000:]
        code, lines = json.loads(result.stdout.splitlines()[-1])
        return code, lines
    if monkeypatch is not None:
        monkeypatch.setattr(forked_writer, '_ENABLED', False)
        if rule == 'refused':
            refuse_start(monkeypatch)
        elif rule not in (None, 'full'):
            chunk, once = rule.split(':')
            fail_writes(monkeypatch, on_chunk(int(chunk), once == 'once'))
    lines = []
    run = DirectRun(load_experiment(STRAIGHT), str(output), time_limit=time_limit,
                    show_progress=False, log=lines.append)
    os.makedirs(output, exist_ok=True)
    code = run.execute()
    if monkeypatch is not None:
        monkeypatch.undo()
    return code, lines


def refuse_start(monkeypatch):
    """Make every `BagWriter` fail to start, as on a full disk."""
    def full(self, *args, **kwargs):
        raise BagWriteError(f'{args[0]}/bag_0.mcap: cannot start the bag ({NO_SPACE})')
    monkeypatch.setattr(bag_module.BagWriter, '__init__', full)


@pytest.mark.system
@pytest.mark.parametrize('writer', WRITERS)
def test_the_direct_engine_on_a_full_tmpfs_fails_in_one_line(small_disk, monkeypatch, writer):
    output = small_disk / 'run'
    code, lines = direct_run(output, writer, 'full', monkeypatch, time_limit=None)
    assert code == 1
    errors = lines[1:]
    assert len(errors) == 1 and NO_SPACE in errors[0], errors
    record = json.loads((output / 'run.json').read_text())
    assert record['status'] == 'failed' and record['exit_code'] == 1
    assert f'{output}/bag/bag_0.mcap: write failed ({NO_SPACE}); the bag is closed with the' \
        in record['message']
    assert record['bag'] == str(output / 'bag')
    counts = read_summary(str(output / 'bag'))
    kept = int(record['message'].split('closed with the ')[1].split()[0])
    assert sum(counts.values()) == kept > 1000
    data = read_run(str(output / 'bag'))
    assert sorted(data.vehicles) == ['f1', 'f2', 'leader']
    # the time the message gives is that of the bag's last message or later
    at = float(record['message'].split()[1])
    assert 1.0 < data.poses['leader'][-1, 0] <= at + 0.005 <= record['simulated_time'] + 0.01
    assert call_main(bag_main, 'cfc-bag', 'info', output)[0] == 0


@pytest.mark.system
@pytest.mark.parametrize('writer', WRITERS)
def test_the_direct_engine_with_a_failed_write_records_the_reason(tmp_path, monkeypatch,
                                                                  writer):
    code, lines = direct_run(tmp_path / 'run', writer, '2:once', monkeypatch)
    assert code == 1
    assert [line for line in lines if 'write failed' in line] == lines[1:]
    assert len(lines) == 2 and 'Traceback' not in lines[1]
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert (record['status'], record['exit_code']) == ('failed', 1)
    assert record['message'].startswith('at ')
    assert f'bag_0.mcap: write failed ({NO_SPACE}); the bag is closed with the' \
        in record['message']
    assert lines[1] == f'wedge3_straight: failed: {record["message"]}'
    assert record['bag'] == str(tmp_path / 'run' / 'bag')
    # No analysis of a run its disk cut short.
    assert not (tmp_path / 'run' / 'metrics.json').exists()
    assert not (tmp_path / 'run' / 'figures').exists()
    kept = int(record['message'].split('closed with the ')[1].split()[0])
    assert sum(read_summary(str(tmp_path / 'run' / 'bag')).values()) == kept > 0
    assert read_run(str(tmp_path / 'run' / 'bag')).poses['leader'].shape[0] > 0


@pytest.mark.system
@pytest.mark.parametrize('writer', WRITERS)
def test_the_direct_engine_on_a_disk_that_stays_full_names_recover(tmp_path, monkeypatch,
                                                                   writer):
    code, lines = direct_run(tmp_path / 'run', writer, '2:all', monkeypatch)
    assert code == 1 and len(lines) == 2
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    bag = tmp_path / 'run' / 'bag'
    assert record['status'] == 'failed'
    assert f'"scripts/cfc-bag recover {bag}"' in record['message']
    assert record['bag'] == f'incomplete: "scripts/cfc-bag recover {bag}" salvages it'
    code, out, err = call_main(bag_main, 'cfc-bag', 'recover', bag)
    assert code == 0 and err == ''
    assert out.strip().endswith(f'into a new bag: {bag}-recovered')
    check_bag(f'{bag}-recovered')


@pytest.mark.system
@pytest.mark.parametrize('writer', WRITERS)
def test_a_run_folder_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, writer):
    code, lines = direct_run(tmp_path / 'run', writer, 'refused', monkeypatch)
    assert code == 1
    assert lines == [f'wedge3_straight: cannot write the run folder {tmp_path}/run: '
                     f'{tmp_path}/run/bag/bag_0.mcap: cannot start the bag ({NO_SPACE})']
    record = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert record['status'] == 'failed' and NO_SPACE in record['message']


# -- the recorder ------------------------------------------------------------------------

@pytest.mark.timeout(60)
def test_the_recorder_closes_its_bag_on_a_failed_write(tmp_path, ros_domain, monkeypatch,
                                                       capsys):
    """cfc-record in this process records a probe's topic; a chunk after 20 of it fails."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain.domain_id))
    writers = []
    original = bag_module.BagWriter.__init__

    def keep(self, *args, **kwargs):
        original(self, *args, **kwargs)
        writers.append(self)
    monkeypatch.setattr(bag_module.BagWriter, '__init__', keep)

    def probe_flushed(head):
        # The first chunk after 20 probe messages are in the file fails.
        topic = writers[0].topics.get('/probe') if writers else None
        return topic is not None and head == bytes([Opcode.CHUNK]) and \
            writers[0]._writer.flushed_counts.get(topic.channel_id, 0) >= 20
    fail_writes(monkeypatch, probe_flushed)
    folder = tmp_path / 'bag'
    stop = threading.Event()
    sent = []

    def probe():
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=ros_domain.domain_id)
        node = rclpy.create_node('probe', context=context)
        publisher = node.create_publisher(String, '/probe', 1000)
        while not stop.is_set():
            publisher.publish(String(data=f'm{len(sent)}'))
            sent.append(1)
            time.sleep(0.005)
        node.destroy_node()
        rclpy.try_shutdown(context=context)

    thread = threading.Thread(target=probe)
    thread.start()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(sys, 'argv', ['cfc-record', str(folder)])
    try:
        code = record_main()
    finally:
        stop.set()
        thread.join()
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert code == 1
    lines = [line for line in capsys.readouterr().err.splitlines()
             if line.startswith('cfc-record')]
    assert len(lines) == 1
    assert lines[0].startswith(f'cfc-record: {folder}/bag_0.mcap: write failed ({NO_SPACE}); '
                               f'the bag is closed with the ')
    kept = int(lines[0].split('closed with the ')[1].split()[0])
    monkeypatch.undo()
    counts = read_summary(str(folder))
    assert sum(counts.values()) == kept
    assert 0 < counts['/probe'] < len(sent)
    with AnyReader([folder]) as reader:
        connection = [c for c in reader.connections if c.topic == '/probe'][0]
        texts = [reader.deserialize(raw, connection.msgtype).data
                 for _, _, raw in reader.messages(connections=[connection])]
    first = int(texts[0][1:])
    assert texts == [f'm{k}' for k in range(first, first + len(texts))]  # none lost between
