"""scripts/repair: a killed, cut or bit-rotten log becomes a finalised file every reader opens."""
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ehas_log.bag import BagError, BagReader, BagWriter, repair

TOPICS = {'/actuator/state': 'sensor_msgs/msg/JointState', '/episode/status': 'std_msgs/msg/String',
          '/clock': 'rosgraph_msgs/msg/Clock'}


def _write(path, compression, count=300):
    with BagWriter(path, {'seed': 3, 'label': 'FLC'}, compression=compression,
                   chunk_size=2048) as bag:
        for topic, type_name in TOPICS.items():
            bag.add_topic(topic, type_name, QoSProfile(depth=10))
        bag.add_metadata('notes', {'operator': 'test'})
        for k in range(count):
            log_time = 9_000_000_000 + 1_000_000 * k
            state = JointState(name=['piston'], position=[k * 1e-6])
            state.header.stamp.sec = k
            bag.write('/actuator/state', state, log_time, sequence=k)
            bag.write('/episode/status', String(data=f'step {k}'), log_time)
            bag.write('/clock', Clock(), log_time)


def _chunks(path):
    with open(path, 'rb') as stream:
        return make_reader(stream).get_summary().chunk_indexes


def _messages_by_chunk(path):
    """``(topic, log_time, publish_time, sequence, data)`` of each chunk of a finalised file."""
    with open(path, 'rb') as stream:
        records = list(StreamReader(stream, emit_chunks=True).records)
        channels = {r.id: r.topic for r in records if isinstance(r, Channel)}
    return [[(channels[m.channel_id], m.log_time, m.publish_time, m.sequence, m.data)
             for m in breakup_chunk(chunk) if isinstance(m, Message)]
            for chunk in records if isinstance(chunk, Chunk)]


def _damage(source, target, flip_chunk, cut_chunk):
    """Flip bytes inside one chunk's data and cut the file in the middle of a later chunk."""
    chunks = _chunks(source)
    data = bytearray(source.read_bytes())
    bad = chunks[flip_chunk]
    middle = bad.chunk_start_offset + bad.chunk_length // 2
    data[middle:middle + 4] = bytes(255 - b for b in data[middle:middle + 4])
    cut = chunks[cut_chunk]
    target.write_bytes(bytes(data[:cut.chunk_start_offset + cut.chunk_length // 2]))


def _rosbags_counts(path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    counts = {}
    # Strict: AnyReader checks every connection's type hash against the embedded definitions.
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, data in reader.messages():
            reader.deserialize(data, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    return counts


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
@pytest.mark.parametrize('flip_chunk', [0, 3], ids=['first_chunk', 'later_chunk'])
def test_repair_keeps_every_intact_message_and_every_reader_opens_the_result(
        tmp_path, capsys, compression, flip_chunk):
    source, damaged, repaired = (tmp_path / name for name in ('full.mcap', 'damaged.mcap',
                                                               'repaired.mcap'))
    _write(source, compression)
    cut_chunk = len(_chunks(source)) - 3
    _damage(source, damaged, flip_chunk, cut_chunk)
    by_chunk = _messages_by_chunk(source)
    # Intact: the chunks before the cut one, except the flipped one.
    expected = [m for index, chunk in enumerate(by_chunk[:cut_chunk]) if index != flip_chunk
                for m in chunk]
    assert 0 < len(expected) < sum(map(len, by_chunk))
    assert repair.main([str(damaged), str(repaired)]) == 0
    captured = capsys.readouterr()
    assert f'wrote {len(expected)} messages on 3 topics' in captured.out
    assert '1 damaged chunk(s) skipped; 0 message(s) without channel skipped' in captured.out
    assert 'Traceback' not in captured.err and 'skipped' in captured.err

    ours = BagReader(repaired)
    assert ours.finalised and ours.verify() == []
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, m.data)
            for m in ours.messages(decoder=None)] == expected
    counts = {topic: sum(m[0] == topic for m in expected) for topic in TOPICS}
    assert {name: info.message_count for name, info in ours.topics.items()} == counts
    source_topics = BagReader(source).topics
    for name, info in ours.topics.items():
        assert (info.type, info.offered_qos_profiles, info.type_hash) == (
            source_topics[name].type, source_topics[name].offered_qos_profiles,
            source_topics[name].type_hash)
    assert ours.settings['seed'] == 3 and ours.settings['label'] == 'FLC'
    assert ours.metadata['notes'] == {'operator': 'test'}
    assert ours.metadata['ehas_repair']['skipped_chunks'] == '1'
    assert '- repaired.mcap' in ours.rosbag2_metadata
    assert f'message_count: {len(expected)}' in ours.rosbag2_metadata
    assert ours.compression == ([compression] if compression != 'none' else ['none'])

    with open(repaired, 'rb') as stream:
        indexed = make_reader(stream)
        summary = indexed.get_summary()
        assert summary.statistics.message_count == len(expected) and summary.chunk_indexes
        assert sum(1 for _ in indexed.iter_messages()) == len(expected)
    assert _rosbags_counts(repaired) == counts


def test_repair_refuses_its_input_an_existing_output_and_non_mcap(tmp_path, capsys):
    source = tmp_path / 'run.mcap'
    _write(source, 'zstd', count=20)
    for argv, expected in (([source, source], 'is the input'),
                           ([source, tmp_path / 'run.mcap'], 'is the input'),
                           ([tmp_path / 'missing.mcap', tmp_path / 'x.mcap'], 'does not exist')):
        assert repair.main([str(a) for a in argv]) == 2
        assert expected in capsys.readouterr().err
    existing = tmp_path / 'existing.mcap'
    existing.write_bytes(b'keep')
    assert repair.main([str(source), str(existing)]) == 2
    assert 'already exists' in capsys.readouterr().err and existing.read_bytes() == b'keep'
    text = tmp_path / 'notes.txt'
    text.write_text('not a log')
    assert repair.main([str(text), str(tmp_path / 'out.mcap')]) == 2
    assert 'not an MCAP file' in capsys.readouterr().err
    assert not (tmp_path / 'out.mcap').exists() and not (tmp_path / 'x.mcap').exists()
    with pytest.raises(BagError, match='is the input'):
        repair.repair(source, source)
