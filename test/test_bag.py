"""The bag writer: rosbag2's layout and schemas, readable by the usual readers; recovery."""

import hashlib
import os
import shutil
import sys

from cfc_bringup.bag import BagError, BagWriter, qos_to_dict, read_summary, recover_bag
from cfc_bringup.msgdefs import DELIMITER, full_definition, type_hash
from cfc_msgs.msg import FormationForce
from helpers.ros_messages import fill_sample
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
import yaml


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
