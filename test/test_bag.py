"""The bag writer: rosbag2's layout and schemas, readable by the usual readers; recovery."""

import hashlib
import os
import shutil
import subprocess
import sys

from cfc_analysis.analysis import read_run
from cfc_bag.bag import (Bag, bag_messages, BagError, BagWriter, check_bag, Decoder,
                         qos_to_dict, read_summary, recover_bag)
from cfc_bag.msgdefs import DELIMITER, full_definition, type_hash
from cfc_bringup.bag_main import main as bag_main
from cfc_msgs.msg import FormationForce
from helpers.cli import call_main
from helpers.ros_messages import fill_sample
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
import yaml

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_full_definition_follows_rosbag2_order():
    text = full_definition('geometry_msgs/msg/PoseStamped')
    names = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    # Depth first, each type's dependencies sorted, every type once.
    assert names == ['geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                     'std_msgs/Header', 'builtin_interfaces/Time']
    assert text.count(DELIMITER) == len(names)
    installed = os.path.join(sys.prefix, 'share', 'geometry_msgs', 'msg', 'PoseStamped.msg')
    assert text.startswith(open(installed).read() + '\n' + DELIMITER + 'MSG: geometry_msgs/Pose\n')


def test_full_definition_of_a_project_type_names_local_dependencies():
    text = full_definition('cfc_msgs/msg/FormationForce')
    names = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert 'cfc_msgs/EdgeForce' in names
    assert 'geometry_msgs/Vector3' in names
    with pytest.raises(LookupError, match='no .msg definition'):
        full_definition('cfc_msgs/msg/NoSuchType')


def write_sample_bag(folder, count, close=True):
    writer = BagWriter(str(folder), flush_period=0.0)
    qos = [qos_to_dict(QoSProfile(depth=10))]
    topic = writer.add_topic('/f1/formation_force', 'cfc_msgs/msg/FormationForce', qos,
                             type_hash('cfc_msgs/msg/FormationForce'))
    messages = []
    for index in range(count):
        message = fill_sample(FormationForce(), index + 1)
        messages.append(message)
        writer.write(topic, serialize_message(message), 1_000 + index, 500 + index)
    if close:
        writer.close()
    return writer, messages


def test_bag_layout_metadata_and_readers(tmp_path):
    folder = tmp_path / 'run_bag'
    write_sample_bag(folder, 25)
    assert sorted(os.listdir(folder)) == ['metadata.yaml', 'run_bag_0.mcap']
    info = yaml.safe_load(open(folder / 'metadata.yaml'))['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 25
    topic = info['topics_with_message_count'][0]
    assert topic['message_count'] == 25
    assert topic['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert info['relative_file_paths'] == ['run_bag_0.mcap']
    # The mcap library with its ROS 2 decoder reads the schema and the CDR payloads.
    with open(folder / 'run_bag_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        decoded = list(reader.iter_decoded_messages())
        assert [m.publish_time for _, _, m, _ in decoded][:2] == [500, 501]
        channel = decoded[0][1]
        assert channel.message_encoding == 'cdr'
        assert decoded[0][0].encoding == 'ros2msg'
        assert 'topic_type_hash' in channel.metadata
        summary = reader.get_summary()
        assert [m.name for m in summary.metadata_indexes] == ['rosbag2']
    # rosbags reads the folder, registering the custom type from the bag's schema.
    with AnyReader([folder]) as reader:
        connection = reader.connections[0]
        assert connection.msgtype == 'cfc_msgs/msg/FormationForce'
        values = [reader.deserialize(raw, connection.msgtype).edges[1].neighbour
                  for _, _, raw in reader.messages()]
    assert values[:2] == [fill_sample(FormationForce(), 1).edges[1].neighbour,
                          fill_sample(FormationForce(), 2).edges[1].neighbour]
    assert read_summary(str(folder)) == {'/f1/formation_force': 25}


def test_messages_round_trip_field_for_field(tmp_path):
    folder = tmp_path / 'rt'
    _, messages = write_sample_bag(folder, 3)
    with open(folder / 'rt_0.mcap', 'rb') as handle:
        decoded = [m for _, _, _, m in make_reader(
            handle, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    for original, copy in zip(messages, decoded):
        assert copy.vehicle == original.vehicle
        assert copy.resultant.x == original.resultant.x
        assert [e.linear_spring.y for e in copy.edges] == \
            [e.linear_spring.y for e in original.edges]


def test_a_killed_writer_leaves_a_file_that_recover_completes_into_a_new_bag(tmp_path):
    folder = tmp_path / 'killed'
    writer, _ = write_sample_bag(folder, 40, close=False)
    writer.flush()
    # What SIGKILL leaves: the file as flushed, no summary, no footer, no metadata.yaml.
    snapshot = tmp_path / 'snapshot'
    shutil.copytree(folder, snapshot)
    assert not (snapshot / 'metadata.yaml').exists()
    with open(snapshot / 'killed_0.mcap', 'ab') as handle:
        handle.write(b'\x05\x10\x00')  # and half a record at the end
    before = digests(snapshot)
    info = recover_bag(str(snapshot), str(tmp_path / 'recovered'))
    assert info['message_count'] == 40
    assert digests(snapshot) == before  # the input is as it was
    assert sorted(os.listdir(tmp_path / 'recovered')) == ['metadata.yaml', 'recovered_0.mcap']
    assert read_summary(str(tmp_path / 'recovered')) == {'/f1/formation_force': 40}
    with AnyReader([tmp_path / 'recovered']) as reader:
        assert sum(1 for _ in reader.messages()) == 40
    # By default beside it, as SOURCE-recovered; never over an existing folder.
    assert recover_bag(str(snapshot))['message_count'] == 40
    assert read_summary(str(tmp_path / 'snapshot-recovered')) == {'/f1/formation_force': 40}
    with pytest.raises(BagError, match='already exists'):
        recover_bag(str(snapshot), str(tmp_path / 'recovered'))
    with pytest.raises(BagError, match='into the bag it reads'):
        recover_bag(str(snapshot), str(snapshot / 'inside'))
    assert digests(snapshot) == before


def digests(folder):
    """Return {name: sha256} of the files in ``folder``."""
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest()
            for name in sorted(os.listdir(folder))}


def test_refuses_a_folder_that_holds_files(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('')
    with pytest.raises(ValueError, match='bag folder is not empty'):
        BagWriter(str(tmp_path / 'full'))


# -- bad bags: refused in one line, never changed ----------------------------------------

def truncated_copy(source, target, chunk=30):
    """Copy the sample bag ``source`` with its file cut inside chunk ``chunk`` (0-based)."""
    shutil.copytree(source, target)
    path = target / f'{source.name}_0.mcap'
    with open(path, 'rb') as handle:
        index = make_reader(handle).get_summary().chunk_indexes[chunk]
    with open(path, 'r+b') as handle:
        handle.truncate(index.chunk_start_offset + index.chunk_length // 2)


def _bad_bags(root):
    """Return {kind: (bag folder, the words its refusal has)}, each made under ``root``."""
    good = root / 'good'
    write_sample_bag(good, 40)
    mcap = 'good_0.mcap'
    bags = {}

    def bag(kind, words, data=None, metadata=True, metadata_text=None):
        folder = root / kind.replace(' ', '_').replace(',', '').replace('.', '_')
        if data is not None:
            folder.mkdir()
            (folder / mcap).write_bytes(data)
            if metadata:
                shutil.copy(good / 'metadata.yaml', folder)
        if metadata_text is not None:
            (folder / 'metadata.yaml').write_text(metadata_text)
        bags[kind] = (folder, words)
        return folder

    truncated_copy(good, root / 'truncated')
    bags['truncated'] = (root / 'truncated', ['truncated (no MCAP footer', 'cfc-bag recover'])
    truncated_copy(good, root / 'truncated_bare')
    os.remove(root / 'truncated_bare' / 'metadata.yaml')
    bags['truncated, no metadata.yaml'] = (root / 'truncated_bare',
                                           ['truncated (no MCAP footer', 'cfc-bag recover'])
    bag('empty', ['empty (0 bytes), not an MCAP file'], b'')
    bag('empty, no metadata.yaml', ['empty (0 bytes)'], b'', metadata=False)
    noise = bytes(range(256)) * 200
    bag('random bytes', ['not an MCAP file'], noise)
    bag('random bytes, no metadata.yaml', ['not an MCAP file'], noise, metadata=False)
    bag('sqlite', ['not an MCAP file (a SQLite database'],
        b'SQLite format 3\x00' + bytes(4000))
    complete = (good / mcap).read_bytes()
    bag('no metadata.yaml', ['no metadata.yaml', 'cfc-bag recover'], complete,
        metadata=False)
    info = yaml.safe_load((good / 'metadata.yaml').read_text())
    info['rosbag2_bagfile_information']['storage_identifier'] = 'sqlite3'
    bag('wrong metadata.yaml', ["storage_identifier is 'sqlite3', not mcap"], complete,
        metadata=False, metadata_text=yaml.safe_dump(info))
    bag('malformed metadata.yaml', ['metadata.yaml: malformed YAML (line 3'], complete,
        metadata=False, metadata_text='rosbag2_bagfile_information:\n  version: [9\n')
    bags['missing folder'] = (root / 'nowhere', ['no such bag folder'])
    return good, bags


@pytest.fixture(scope='module')
def bad_bags(tmp_path_factory):
    return _bad_bags(tmp_path_factory.mktemp('bags'))


KINDS = ['truncated', 'truncated, no metadata.yaml', 'empty', 'empty, no metadata.yaml',
         'random bytes', 'random bytes, no metadata.yaml', 'sqlite', 'no metadata.yaml',
         'wrong metadata.yaml', 'malformed metadata.yaml', 'missing folder']


def _tree(folder):
    """Return {relative path: sha256} of every file under ``folder``."""
    return {os.path.relpath(os.path.join(top, name), folder):
            hashlib.sha256(open(os.path.join(top, name), 'rb').read()).hexdigest()
            for top, _, names in os.walk(folder) for name in names}


@pytest.mark.parametrize('command', ['info', 'replay', 'plot', 'metrics', 'animate',
                                     'compare'])
@pytest.mark.parametrize('kind', KINDS)
def test_a_bad_bag_is_refused_in_one_line_exit_2_and_left_as_it_was(bad_bags, kind, command):
    folder, words = bad_bags[1][kind]
    root = folder.parent
    before = _tree(root)
    code, out, err = call_main(bag_main, 'cfc-bag', command, folder)
    assert (code, out) == (2, ''), err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f'cfc-bag: {folder}')
    for word in words:
        assert word in err, err
    assert _tree(root) == before  # nothing changed, nothing written (figures, GIF)


@pytest.mark.parametrize('kind', ['random bytes', 'random bytes, no metadata.yaml', 'empty',
                                  'empty, no metadata.yaml', 'sqlite', 'missing folder'])
def test_recover_refuses_what_is_not_mcap_and_writes_nothing(bad_bags, kind):
    folder, words = bad_bags[1][kind]
    before = _tree(folder.parent)
    code, out, err = call_main(bag_main, 'cfc-bag', 'recover', folder)
    assert (code, out) == (2, '')
    assert len(err.strip().splitlines()) == 1 and words[0] in err, err
    assert _tree(folder.parent) == before


@pytest.mark.parametrize('kind, kept', [('truncated', 30), ('truncated, no metadata.yaml', 30),
                                        ('no metadata.yaml', 40), ('wrong metadata.yaml', 40),
                                        ('malformed metadata.yaml', 40)])
def test_recover_writes_a_new_bag_and_leaves_its_input(tmp_path, kind, kept):
    _, bags = _bad_bags(tmp_path)
    folder = bags[kind][0]
    before = _tree(folder)
    output = tmp_path / 'out'
    code, out, err = call_main(bag_main, 'cfc-bag', 'recover', folder, '-o', output)
    assert (code, err) == (0, '')
    assert out == (f'recovered {kept} messages (0.000 s, 1 topics) of {folder} into a new '
                   f'bag: {output}\n')
    assert _tree(folder) == before
    assert read_summary(str(output)) == {'/f1/formation_force': kept}
    with AnyReader([output]) as reader:
        assert sum(1 for _ in reader.messages()) == kept
    assert call_main(bag_main, 'cfc-bag', 'info', output)[0] == 0
    # Once more into the same folder: refused, and the new bag stays as it is.
    written = _tree(output)
    code, out, err = call_main(bag_main, 'cfc-bag', 'recover', folder, '-o', output)
    assert (code, out) == (2, '')
    assert err == f'cfc-bag: {output}: already exists; recover writes a new bag (give it ' \
        'another output folder)\n'
    assert _tree(output) == written and _tree(folder) == before
    # By default beside it.
    code, out, _ = call_main(bag_main, 'cfc-bag', 'recover', folder)
    assert code == 0 and out.endswith(f'into a new bag: {folder}-recovered\n')
    assert read_summary(f'{folder}-recovered') == {'/f1/formation_force': kept}


def test_the_messages_of_chosen_topics_decode_with_the_bags_own_definitions(tmp_path):
    # Two topics, each message in a chunk of its own and interleaved: only the chosen
    # topic's come back, in the order written, and decode to the fields written (the
    # definitions from the bag alone: no type of this process is registered).
    folder = tmp_path / 'two'
    writer = BagWriter(str(folder), flush_period=0.0)
    odom = writer.add_topic('/f1/odom', 'nav_msgs/msg/Odometry', [],
                            type_hash('nav_msgs/msg/Odometry'))
    force = writer.add_topic('/f1/formation_force', 'cfc_msgs/msg/FormationForce', [],
                             type_hash('cfc_msgs/msg/FormationForce'))
    for index in range(6):
        message = Odometry()
        message.header.stamp.sec = index
        message.pose.pose.position.x = 0.5 * index
        writer.write(odom, serialize_message(message), 10 * index, 10 * index)
        writer.write(force, serialize_message(FormationForce()), 10 * index + 5,
                     10 * index + 5)
    writer.close()
    bag = check_bag(str(folder))
    chosen = list(bag_messages(bag, lambda topic, kind: kind == 'nav_msgs/msg/Odometry'))
    assert [(topic, kind, time) for topic, kind, time, _, _ in chosen] == [
        ('/f1/odom', 'nav_msgs/msg/Odometry', 10 * index) for index in range(6)]
    decode = Decoder()
    decoded = [decode(kind, definition, data) for _, kind, _, data, definition in chosen]
    assert [(m.header.stamp.sec, m.pose.pose.position.x) for m in decoded] == [
        (index, 0.5 * index) for index in range(6)]
    assert list(bag_messages(bag, lambda topic, kind: False)) == []


def test_a_bag_with_a_corrupt_chunk_is_refused_where_it_is_decoded(tmp_path):
    folder = tmp_path / 'corrupt'
    writer = BagWriter(str(folder), flush_period=0.0)  # a chunk for each message
    topic = writer.add_topic('/leader/odom', 'nav_msgs/msg/Odometry', [],
                             type_hash('nav_msgs/msg/Odometry'))
    for index in range(40):
        message = Odometry()
        message.header.stamp.sec = index
        writer.write(topic, serialize_message(message), index, index)
    writer.close()
    path = folder / 'corrupt_0.mcap'
    with open(path, 'rb') as handle:
        index = make_reader(handle).get_summary().chunk_indexes[20]
    data = bytearray(path.read_bytes())
    middle = index.chunk_start_offset + index.chunk_length // 2
    data[middle:middle + 16] = bytes(b ^ 0xA5 for b in data[middle:middle + 16])
    path.write_bytes(bytes(data))
    before = _tree(folder)
    # The summary is sound: info reads it; decoding the data meets the corrupt chunk. (The
    # file is named where its records are wrong, the bag where a message is; which one
    # the flipped bytes hit depends on where the chunk's records fall.)
    assert call_main(bag_main, 'cfc-bag', 'info', folder)[0] == 0
    with pytest.raises(BagError,
                       match=f'{folder}(/corrupt_0.mcap)?: unreadable .*cfc-bag recover'):
        read_run(str(folder))
    code, out, err = call_main(bag_main, 'cfc-bag', 'metrics', folder)
    assert (code, out) == (2, '') and len(err.strip().splitlines()) == 1, err
    # recover keeps every message before it.
    assert recover_bag(str(folder), str(tmp_path / 'kept'))['message_count'] == 20
    assert _tree(folder) == before


def test_the_cfc_bag_script_refuses_a_bad_bag_in_one_line(bad_bags):
    folder, _ = bad_bags[1]['random bytes']
    result = subprocess.run([os.path.join(TOP, 'scripts', 'cfc-bag'), 'metrics', str(folder)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr == f'cfc-bag: {folder}/good_0.mcap: not an MCAP file (it does not ' \
        'start with the MCAP magic)\n'


def test_the_plain_qos_profiles_are_written_as_rclpys():
    # The direct engine writes the offered QoS from the plain profiles; the nodes offer
    # rclpy's, made of them: the bag's metadata must not tell the two apart.
    from cfc_common import lockstep, qos, qos_profiles
    pairs = [(qos_profiles.DATA, qos.DATA_QOS),
             (qos_profiles.LOCKSTEP_DATA, qos.LOCKSTEP_DATA_QOS),
             (qos_profiles.LATCHED, qos.LATCHED_QOS), (qos_profiles.CHANGES, qos.CHANGES_QOS),
             (qos_profiles.MARKER, qos.MARKER_QOS), (qos_profiles.CLOCK, lockstep.CLOCK_QOS),
             (qos_profiles.ACK, lockstep.ACK_QOS)]
    for plain, ros in pairs:
        assert qos_to_dict(plain) == qos_to_dict(ros), plain
    zero = {'sec': 0, 'nsec': 0}
    assert qos_to_dict(qos_profiles.LATCHED) == {
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': zero, 'lifespan': zero,
        'liveliness': 'system_default', 'liveliness_lease_duration': zero,
        'avoid_ros_namespace_conventions': False}


def test_a_reader_that_leaves_early_ends_cfc_bag_quietly(tmp_path):
    # `cfc-bag info BAG | head -1`: the pipe closed before the output is written is not
    # an error of the bag: no message, the code of a tool SIGPIPE ends (128 + 13).
    write_sample_bag(tmp_path / 'bag', 3)
    process = subprocess.Popen([os.path.join(TOP, 'scripts', 'cfc-bag'), 'info',
                                str(tmp_path / 'bag')], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    process.stdout.close()
    err = process.stderr.read()
    assert (process.wait(timeout=120), err) == (141, '')


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_bag_messages_yields_what_mcaps_reader_does_in_file_order(tmp_path, compression):
    """Our chunk reader (bag_messages) against mcap's own, on a file of many small chunks."""
    path = tmp_path / 'many.mcap'
    with open(path, 'wb') as stream:
        writer = Writer(stream, chunk_size=300, compression=CompressionType[compression.upper()])
        writer.start('ros2', 'test')
        schema = writer.register_schema('nav_msgs/msg/Odometry', 'ros2msg', b'odometry')
        other = writer.register_schema('cfc_msgs/msg/FormationForce', 'ros2msg', b'force')
        odometry = [writer.register_channel(f'/f{i}/odom', 'cdr', schema) for i in (1, 2)]
        force = writer.register_channel('/f1/formation_force', 'cdr', other)
        for index in range(400):
            channel = (odometry[index % 2], force)[index % 5 == 4]
            writer.add_message(channel, log_time=1000 + index, publish_time=index,
                               data=bytes([index % 256]) * (index % 37 + 1), sequence=index)
        writer.finish()
    with open(path, 'rb') as handle:
        expected = [(c.topic, s.name, m.log_time, m.data, s.data) for s, c, m in
                    make_reader(handle).iter_messages(log_time_order=False)
                    if c.topic.endswith('/odom')]
    bag = Bag(str(tmp_path), [str(path)], {}, {})
    got = list(bag_messages(bag, lambda topic, kind: topic.endswith('/odom')))
    assert len(got) == 320 and got == expected
    assert list(bag_messages(bag, lambda topic, kind: False)) == []
