"""MCAP writer and reader: format (rosbag2 ros2 profile), round trips, damage and recovery."""
import os

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from ehas_log.bag import (BagDamagedError, BagError, BagFormatError, BagReader,
                                BagSchemaError, BagTopicError, BagWriter, msgdefs, qos)

def _stamp(k):
    return Time(sec=1000 + k, nanosec=123 * k)


def _joint_state(k):
    message = JointState(name=['piston', 'rod'], position=[1e-3 * k, -2.5], velocity=[0.1 * k],
                         effort=[1e4 + k, float('inf')])
    message.header.stamp = _stamp(k)
    message.header.frame_id = 'cylinder'
    return message


def _wrench(k):
    message = WrenchStamped()
    message.header.stamp = _stamp(k)
    message.wrench.force.x = 500.0 * float(np.sin(k))
    message.wrench.torque.z = -float(k)
    return message


def _parameter_event(k):
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                           double_array_value=[0.5 * k, 2.0])
    return ParameterEvent(stamp=_stamp(k), node='/fuzzy_controller',
                          changed_parameters=[Parameter(name='error_gain', value=value)],
                          new_parameters=[Parameter(name='n', value=ParameterValue(
                              type=ParameterType.PARAMETER_INTEGER, integer_value=k))])


#: Every message type the project logs, with a factory of distinct messages.
MESSAGES = {
    '/actuator/state': ('sensor_msgs/msg/JointState', _joint_state),
    '/scenario/load': ('geometry_msgs/msg/WrenchStamped', _wrench),
    '/clock': ('rosgraph_msgs/msg/Clock', lambda k: Clock(clock=_stamp(k))),
    '/episode/status': ('std_msgs/msg/String', lambda k: String(data=f'{{"episode": {k}}} ü')),
    '/value': ('std_msgs/msg/Float64', lambda k: Float64(data=k / 3.0)),
    '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', _parameter_event),
}


def _write_all(path, count=40, compression='zstd', chunk_size=1024, metadata=None):
    sent = []
    with BagWriter(path, metadata or {'seed': 7}, compression=compression,
                   chunk_size=chunk_size) as bag:
        for topic, (type_name, _) in MESSAGES.items():
            bag.add_topic(topic, type_name, QoSProfile(depth=10))
        for k in range(count):
            for topic, (_, factory) in MESSAGES.items():
                message = factory(k)
                log_time = 5_000_000_000 + 1_000_000 * k
                bag.write(topic, message, log_time, publish_time_ns=log_time - 17, sequence=k)
                sent.append((topic, message, log_time))
    return sent


def _as_plain(message):
    """Field values of a generated rclpy message, recursively (for comparison across decoders)."""
    if hasattr(message, 'get_fields_and_field_types'):
        return {name: _as_plain(getattr(message, name))
                for name in message.get_fields_and_field_types()}
    if isinstance(message, (list, tuple)) or hasattr(message, 'tolist'):
        return [_as_plain(item) for item in (message.tolist() if hasattr(message, 'tolist')
                                              else message)]
    return message


def _mcap_ros2_plain(decoded, like):
    """Same shape as :func:`_as_plain` for an mcap_ros2 decoded object, guided by ``like``."""
    if isinstance(like, dict):
        return {name: _mcap_ros2_plain(getattr(decoded, name), like[name]) for name in like}
    if isinstance(like, list):
        return [_mcap_ros2_plain(item, sub) for item, sub in zip(decoded, like)]
    return decoded


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_round_trip_every_type_with_both_decoders(tmp_path, compression):
    path = tmp_path / 'all.mcap'
    sent = _write_all(path, compression=compression)
    reader = BagReader(path)
    assert reader.compression == [compression]
    assert reader.message_count == len(sent)
    ours = list(reader.messages())
    assert [(m.topic, m.log_time_ns) for m in ours] == [(t, lt) for t, _, lt in sent]
    assert all(m.publish_time_ns == m.log_time_ns - 17 for m in ours)
    assert [m.message for m in ours] == [message for _, message, _ in sent]
    independent = list(reader.messages(decoder='mcap_ros2'))
    for got, (_, message, _) in zip(independent, sent):
        plain = _as_plain(message)
        assert _mcap_ros2_plain(got.message, plain) == plain
    # The mcap library's indexed reader with mcap_ros2's decoder: no code of ours on the path.
    with open(path, 'rb') as stream:
        external = list(make_reader(stream, decoder_factories=[DecoderFactory()])
                        .iter_decoded_messages(log_time_order=False))
    assert len(external) == len(sent)
    for (_, channel, record, decoded), (topic, message, log_time) in zip(external, sent):
        assert channel.topic == topic
        assert record.log_time == log_time
        plain = _as_plain(message)
        assert _mcap_ros2_plain(decoded, plain) == plain


def _expected_definition(*parts):
    """Concatenate .msg files by hand the way rosbag2 documents it."""
    texts = []
    for index, type_name in enumerate(parts):
        package, name = type_name.split('/')
        with open(os.path.join(msgdefs.share_directory(package), 'msg', name + '.msg')) as f:
            text = f.read()
        texts.append(text if index == 0 else '=' * 80 + f'\nMSG: {type_name}\n' + text)
    return '\n'.join(texts)


def test_messages_written_from_objects_have_the_exact_cdr_length(tmp_path,
                                                                 decode_independently):
    # rclpy's serialize_message returns the estimated length: stray bytes follow an empty
    # float64 sequence (velocity, effort), which rosbags rejects. What DDS would send is kept.
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore
    from std_msgs.msg import Empty
    from ehas_log.bag.episode_log import write_run

    sparse = JointState(name=['piston'], position=[1e-3])
    sparse.header.frame_id = 'ab'
    array_parameter = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY)
    cases = {'/sparse': sparse, '/bare': JointState(), '/empty': Empty(),
             '/events': ParameterEvent(node='/n', new_parameters=[
                 Parameter(name='gains', value=array_parameter)])}
    cases.update({topic: factory(3) for topic, (_, factory) in MESSAGES.items()})
    path = tmp_path / 'objects.mcap'
    with BagWriter(path) as bag:
        for topic, message in cases.items():
            bag.add_topic(topic, msgdefs.normalize_type(
                f'{type(message).__module__.split(".")[0]}/msg/{type(message).__name__}'))
            bag.write(topic, message, 1)
    assert len(serialize_message(sparse)) > len(
        next(BagReader(path).messages('/sparse', decoder=None)).data)
    store = get_typestore(Stores.ROS2_JAZZY)
    for stored in BagReader(path).messages(decoder=None):
        message = cases[stored.topic]
        assert deserialize_message(stored.data, type(message)) == message
        # rosbags' own serialiser writes as many bytes (rclpy leaves padding bytes
        # uninitialised, so only lengths compare).
        assert len(store.serialize_cdr(store.deserialize_cdr(stored.data, stored.type),
                                       stored.type)) == len(stored.data), stored.topic
    assert decode_independently(path) == BagReader(path).message_counts
    # Episode logs (JointState without efforts) open in rosbags and mcap_ros2 too, written
    # under a temporary name they name their final one.
    time = np.arange(0.0, 0.01, 1e-3)
    episode = tmp_path / 'episode.mcap'
    write_run(tmp_path / '.episode.mcap.part', time, time, time, time, load=time,
              final_name=episode.name)
    os.replace(tmp_path / '.episode.mcap.part', episode)
    reader = BagReader(episode)
    assert decode_independently(episode) == reader.message_counts
    assert yaml.safe_load(reader.rosbag2_metadata)['relative_file_paths'] == ['episode.mcap']
    with pytest.raises(BagError, match='final_name'):
        BagWriter(tmp_path / 'x.mcap', final_name='a/x.mcap')


def test_schema_channel_and_metadata_follow_the_rosbag2_profile(tmp_path):
    path = tmp_path / 'profile.mcap'
    offered = QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with BagWriter(path, {'gains': {'error_gain': 1.5}, 'X0': 235e-5, 'scenario': 'excavator',
                          'seed': 3}) as bag:
        bag.add_topic('actuator/state', 'sensor_msgs/JointState', offered)
        bag.add_topic('/scenario/load', 'geometry_msgs/msg/WrenchStamped')
        bag.write('actuator/state', _joint_state(1), 42)
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == 'ros2'
    assert header.library.startswith('ehas_log/')
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {'sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped'}
    assert all(s.encoding == 'ros2msg' for s in schemas.values())
    assert schemas['sensor_msgs/msg/JointState'].data.decode() == _expected_definition(
        'sensor_msgs/JointState', 'std_msgs/Header', 'builtin_interfaces/Time')
    # Dependencies of one file are sorted; each type appears once, depth first.
    assert schemas['geometry_msgs/msg/WrenchStamped'].data.decode() == _expected_definition(
        'geometry_msgs/WrenchStamped', 'geometry_msgs/Wrench', 'geometry_msgs/Vector3',
        'std_msgs/Header', 'builtin_interfaces/Time')
    channels = {c.topic: c for c in summary.channels.values()}
    state = channels['/actuator/state']
    assert state.message_encoding == 'cdr'
    assert set(state.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
    assert state.metadata['topic_type_hash'].startswith('RIHS01_')
    profile = yaml.safe_load(state.metadata['offered_qos_profiles'])
    assert profile == [{
        'history': 'keep_last', 'depth': 5, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'system_default',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False}]
    assert list(profile[0]) == ['history', 'depth', 'reliability', 'durability', 'deadline',
                                'lifespan', 'liveliness', 'liveliness_lease_duration',
                                'avoid_ros_namespace_conventions']
    assert channels['/scenario/load'].metadata['offered_qos_profiles'] == ''
    rosbag2 = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert rosbag2['version'] == 9 and rosbag2['storage_identifier'] == 'mcap'
    assert rosbag2['message_count'] == 1
    assert rosbag2['starting_time'] == {'nanoseconds_since_epoch': 42}
    topics = {t['topic_metadata']['name']: t for t in rosbag2['topics_with_message_count']}
    assert topics['/actuator/state']['message_count'] == 1
    assert topics['/actuator/state']['topic_metadata']['offered_qos_profiles'] == profile
    settings = BagReader(path).settings
    assert settings['gains'] == {'error_gain': 1.5} and settings['X0'] == 235e-5
    assert settings['scenario'] == 'excavator' and settings['seed'] == 3
    assert settings['software_version']


def test_a_message_log_is_written_as_received(tmp_path, decode_independently):
    # What the graph client keeps of an episode: bytes, reception and source times, sequence
    # numbers and offers, written in reception order under a temporary name.
    from rclpy.serialization import serialize_message

    from ehas_log.bag.capture import MessageLog
    log = MessageLog({'/s': 'std_msgs/msg/String', '/j': 'sensor_msgs/msg/JointState',
                      '/quiet': 'std_msgs/msg/String', '/none': 'std_msgs/msg/String'})
    latched = QoSProfile(depth=3, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    log.offers = {'/s': [latched], '/j': [QoSProfile(depth=7)], '/quiet': [latched]}
    sent = [('/j', _joint_state(1), 5_000, 4_000, 11), ('/s', String(data='a'), 3_000, 2_000, 7),
            ('/s', String(data='b'), 9_000, 8_500, 8)]
    for topic, message, received, published, sequence in sent:
        log.append(topic, serialize_message(message),
                   {'received_timestamp': received, 'source_timestamp': published,
                    'publication_sequence_number': sequence})
    path = tmp_path / 'episode.mcap'
    assert log.write(path, {'label': 'live'}) == path
    assert sorted(os.listdir(tmp_path)) == ['episode.mcap']
    reader = BagReader(path)
    assert reader.settings['label'] == 'live'
    assert yaml.safe_load(reader.rosbag2_metadata)['relative_file_paths'] == ['episode.mcap']
    # A topic with offers but no message is kept (as rosbag2 does), one with neither is not.
    assert set(reader.topics) == {'/s', '/j', '/quiet'}
    assert 'transient_local' in reader.topics['/s'].offered_qos_profiles
    assert 'depth: 7' in reader.topics['/j'].offered_qos_profiles
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence)
            for m in reader.messages(decoder=None)] == [
        ('/s', 3_000, 2_000, 7), ('/j', 5_000, 4_000, 11), ('/s', 9_000, 8_500, 8)]
    assert [m.message.data for m in reader.messages('/s')] == ['a', 'b']
    assert decode_independently(path) == {'/s': 2, '/j': 1}
    later = log.since(4_000)
    assert later.message_counts == {'/j': 1, '/s': 1}
    log.discard()
    with pytest.raises(BagError, match='discarded'):
        log.write(tmp_path / 'again.mcap')
    assert later.message_counts == {'/j': 1, '/s': 1}
    assert sorted(os.listdir(tmp_path)) == ['episode.mcap']


def test_qos_yaml_round_trip_and_matching_rules():
    profiles = [QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT),
                QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)]
    parsed = qos.profiles_from_yaml(qos.profiles_to_yaml(profiles))
    assert [qos.profile_to_dict(p) for p in parsed] == [qos.profile_to_dict(p) for p in profiles]
    # Older bags store the policies as integers.
    legacy = qos.profiles_from_yaml('- history: 1\n  depth: 4\n  reliability: 2\n'
                                    '  durability: 1\n')
    assert legacy[0].reliability == ReliabilityPolicy.BEST_EFFORT and legacy[0].depth == 4
    request = qos.request_for_offers(profiles)
    assert request.reliability == ReliabilityPolicy.BEST_EFFORT
    assert request.durability == DurabilityPolicy.VOLATILE
    latched = qos.request_for_offers([QoSProfile(depth=1,
                                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)])
    assert latched.reliability == ReliabilityPolicy.RELIABLE
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.offer_for_recorded(profiles).durability == DurabilityPolicy.VOLATILE
    assert qos.offer_for_recorded(profiles[1:]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    with pytest.raises(BagError, match='reliability'):
        qos.profiles_from_yaml('- reliability: sometimes\n')


def test_writer_rejects_bad_settings_and_input(tmp_path):
    path = tmp_path / 'w.mcap'
    with pytest.raises(BagError, match="compression 'gzip'"):
        BagWriter(path, compression='gzip')
    with pytest.raises(BagError, match='chunk_size 10'):
        BagWriter(path, chunk_size=10)
    with pytest.raises(BagError, match='does not exist'):
        BagWriter(tmp_path / 'missing' / 'w.mcap')
    with BagWriter(path) as bag:
        bag.add_topic('/a', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='not registered'):
            bag.write('/b', String(), 0)
        with pytest.raises(BagError, match='has type std_msgs/msg/String'):
            bag.write('/a', Float64(), 0)
        with pytest.raises(BagError, match='log_time_ns 1.5'):
            bag.write('/a', String(), 1.5)
        with pytest.raises(BagError, match='out of range'):
            bag.write('/a', String(), -1)
        with pytest.raises(BagError, match='already registered'):
            bag.add_topic('/a', 'std_msgs/msg/Float64')
        with pytest.raises(BagSchemaError, match='not a ROS interface name'):
            bag.add_topic('/c', 'JointState')
        with pytest.raises(BagSchemaError, match='nonexistent_msgs'):
            bag.add_topic('/c', 'nonexistent_msgs/msg/Thing')
    with pytest.raises(BagError, match='already exists'):
        BagWriter(path)
    with pytest.raises(BagError, match='closed'):
        bag.write('/a', String(), 0)


def test_not_mcap_and_missing_topic(tmp_path):
    text = tmp_path / 'notes.mcap'
    text.write_text('time,load\n0,0\n')
    with pytest.raises(BagFormatError, match='notes.mcap: not an MCAP file'):
        BagReader(text)
    with pytest.raises(BagError, match='does not exist'):
        BagReader(tmp_path / 'nothing.mcap')
    path = tmp_path / 'all.mcap'
    _write_all(path, count=2)
    with pytest.raises(BagTopicError, match=r"\['/nope'\] not in the file; available: "):
        list(BagReader(path).messages(['/clock', 'nope']))


def _chunk_message_counts(path):
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return summary.chunk_indexes


def test_truncated_file_recovers_every_complete_chunk(tmp_path):
    path = tmp_path / 'full.mcap'
    sent = _write_all(path, count=60)
    chunks = _chunk_message_counts(path)
    assert len(chunks) > 5
    cut = chunks[4].chunk_start_offset + chunks[4].chunk_length // 2
    truncated = tmp_path / 'cut.mcap'
    truncated.write_bytes(path.read_bytes()[:cut])
    with pytest.raises(BagDamagedError, match='cut.mcap: truncated at byte') as caught:
        BagReader(truncated)
    reader = BagReader(truncated, recover=True)
    recovered = list(reader.messages())
    assert caught.value.recoverable_messages == len(recovered) == reader.message_count
    # Exactly the messages of the first four chunks, in order, intact.
    all_messages = list(BagReader(path).messages(decoder=None))
    expected = [m for m in all_messages if m.log_time_ns <= chunks[3].message_end_time]
    assert [m.data for m in recovered] == [m.data for m in expected][:len(recovered)]
    assert len(recovered) == len(expected)
    assert [m.message for m in recovered] == [message for _, message, _ in sent[:len(recovered)]]
    assert not reader.finalised and reader.damage


def test_corrupted_chunk_is_reported_and_skipped(tmp_path):
    path = tmp_path / 'full.mcap'
    _write_all(path, count=60, compression='none')
    chunks = _chunk_message_counts(path)
    data = bytearray(path.read_bytes())
    bad = chunks[2]
    middle = bad.chunk_start_offset + bad.chunk_length - 40
    data[middle:middle + 8] = b'\xff' * 8
    corrupted = tmp_path / 'bitrot.mcap'
    corrupted.write_bytes(bytes(data))
    reader = BagReader(corrupted)
    with pytest.raises(BagDamagedError, match=f'chunk at byte {bad.chunk_start_offset} skipped'):
        list(reader.messages())
    with pytest.raises(BagDamagedError, match='crc validation failed'):
        BagReader(corrupted).verify()
    recovering = BagReader(corrupted, recover=True)
    kept = list(recovering.messages(decoder=None))
    original = list(BagReader(path).messages(decoder=None))
    lost = [m for m in original
            if bad.message_start_time <= m.log_time_ns <= bad.message_end_time]
    assert 0 < len(lost) < len(original)
    survivors = [m.data for m in original if m not in lost]
    assert [m.data for m in kept] == survivors
    assert recovering.damage


def _raw_file(path, schema_name, schema_data, message_data=b'\x00\x01\x00\x00\x00\x00\x00\x00'):
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema(schema_name, 'ros2msg', schema_data)
        channel = writer.register_channel('/custom', 'cdr', schema)
        writer.add_message(channel, 1, message_data, 1)
        writer.finish()


def test_unknown_schema(tmp_path):
    path = tmp_path / 'custom.mcap'
    # A valid CDR float64 of a type that is not installed: the schema text alone decodes it.
    _raw_file(path, 'nonexistent_msgs/msg/Gauge', b'float64 value\n',
              b'\x00\x01\x00\x00' + np.float64(2.5).tobytes())
    reader = BagReader(path)
    with pytest.raises(BagSchemaError, match="'nonexistent_msgs/msg/Gauge' has no installed"):
        list(reader.messages())
    assert [m.message.value for m in reader.messages(decoder='mcap_ros2')] == [2.5]
    assert len(list(reader.messages(decoder=None))) == 1
    broken = tmp_path / 'broken.mcap'
    _raw_file(broken, 'nonexistent_msgs/msg/Gauge', b'float64[ value ]]\n')
    with pytest.raises(BagSchemaError, match='does not parse'):
        list(BagReader(broken).messages(decoder='mcap_ros2'))
    with pytest.raises(BagError, match="decoder 'json'"):
        list(reader.messages(decoder='json'))


def _without_chunk(original, bad):
    return [m.data for m in original
            if not bad.message_start_time <= m.log_time_ns <= bad.message_end_time]


def test_corrupted_record_framing_resumes_at_the_next_indexed_chunk(tmp_path):
    path = tmp_path / 'full.mcap'
    _write_all(path, count=60, compression='none')
    chunks = _chunk_message_counts(path)
    original = list(BagReader(path).messages(decoder=None))
    bad = chunks[3]
    data = bytearray(path.read_bytes())
    # Opcode and length of the chunk record: the framing itself is destroyed.
    data[bad.chunk_start_offset:bad.chunk_start_offset + 9] = b'\xff' * 9
    garbled = tmp_path / 'garbled.mcap'
    garbled.write_bytes(bytes(data))
    with pytest.raises(BagDamagedError, match=f'corrupted at byte {bad.chunk_start_offset}'):
        list(BagReader(garbled).messages())
    reader = BagReader(garbled, recover=True)
    assert [m.data for m in reader.messages(decoder=None)] == _without_chunk(original, bad)
    assert 'resumed at the next chunk' in reader.damage[0]
    # An unknown opcode with a plausible length is skipped by the mcap parser without error;
    # the summary's message count still reveals the loss.
    data = bytearray(path.read_bytes())
    data[bad.chunk_start_offset] = 0x7f
    silent = tmp_path / 'silent.mcap'
    silent.write_bytes(bytes(data))
    with pytest.raises(BagDamagedError, match='messages in the summary were not found'):
        BagReader(silent).verify()
    kept = list(BagReader(silent, recover=True).messages(decoder=None))
    assert [m.data for m in kept] == _without_chunk(original, bad)
