"""rosbag2 bag directories (metadata.yaml + <name>_0.mcap): writing, reading, the tools."""
import os

import numpy as np
import pytest
import yaml

from ehas_log import analysis
from ehas_log.bag import BagError, BagFormatError, BagReader, BagWriter, info, repair
from ehas_log.bag.episode_log import write_run


def test_writer_makes_the_layout_ros2_bag_record_writes(tmp_path, decode_independently):
    from rosbags.rosbag2 import Reader

    directory = tmp_path / 'run1'
    time = np.arange(0.0, 0.05, 1e-3)
    with BagWriter(directory, {'seed': 3}, directory=True) as bag:
        bag.add_topic('/actuator/state', 'sensor_msgs/msg/JointState')
        assert not (directory / 'metadata.yaml').exists()  # written when finalised
    assert sorted(os.listdir(directory)) == ['metadata.yaml', 'run1_0.mcap']
    assert bag.path == os.path.join(directory, 'run1_0.mcap')
    document = yaml.safe_load((directory / 'metadata.yaml').read_text())
    info_block = document['rosbag2_bagfile_information']
    assert info_block['storage_identifier'] == 'mcap' and info_block['version'] == 9
    assert info_block['relative_file_paths'] == ['run1_0.mcap']
    # The same metadata is embedded in the file.
    assert yaml.safe_load(BagReader(directory).rosbag2_metadata) == info_block

    write_run(tmp_path / 'episode.mcap', time, time, time, time, load=time)
    counts = BagReader(tmp_path / 'episode.mcap').message_counts
    assert repair.main([str(tmp_path / 'episode.mcap'), str(tmp_path / 'episode')]) == 0
    episode = tmp_path / 'episode'
    # rosbags' rosbag2 Reader opens the directory from metadata.yaml.
    with Reader(episode) as reader:
        assert reader.message_count == sum(counts.values())
        assert {c.topic: c.msgcount for c in reader.connections} == counts
    assert decode_independently(episode) == counts
    reader = BagReader(episode)
    assert reader.source == str(episode) and reader.path.endswith('episode_0.mcap')
    series = analysis.load_log(episode)
    assert series.label == 'episode' and series.time.size == time.size


def test_refused_outputs_and_inputs_name_the_problem(tmp_path):
    existing = tmp_path / 'existing'
    existing.mkdir()
    with pytest.raises(BagError, match='already exists'):
        BagWriter(existing, directory=True)
    with pytest.raises(BagError, match='does not exist'):
        BagWriter(tmp_path / 'missing' / 'bag', directory=True)
    with pytest.raises(BagError, match='bare .mcap'):
        BagWriter(tmp_path / 'x', directory=True, final_name='x.mcap')
    # A failed start leaves no directory behind.
    discarded = BagWriter(tmp_path / 'discarded', directory=True)
    discarded.discard()
    assert not (tmp_path / 'discarded').exists()

    with pytest.raises(BagFormatError, match='without metadata.yaml or .mcap'):
        BagReader(existing)
    (existing / 'a.mcap').write_bytes(b'')
    (existing / 'b.mcap').write_bytes(b'')
    with pytest.raises(BagError, match=r"2 \.mcap files \['a.mcap', 'b.mcap'\]"):
        BagReader(existing)
    for text, match in (
            ('rosbag2_bagfile_information: {storage_identifier: sqlite3, '
             'relative_file_paths: [a.db3]}', "storage 'sqlite3'"),
            ('rosbag2_bagfile_information: {storage_identifier: mcap, '
             'relative_file_paths: [a.mcap, b.mcap]}', 'a bag of 2 files'),
            ('other: 1', 'not a rosbag2 metadata file'),
            ('{[', 'not a rosbag2 metadata file')):
        (existing / 'metadata.yaml').write_text(text)
        with pytest.raises(BagError, match=match):
            BagReader(existing)


def test_a_killed_recording_directory_opens_with_recover_and_repairs(tmp_path, capsys):
    time = np.arange(0.0, 0.05, 1e-3)
    source = tmp_path / 'source.mcap'
    write_run(source, time, time, time, time, chunk_size=1024)
    # What a recorder killed with SIGKILL leaves: the .mcap without footer, no metadata.yaml.
    killed = tmp_path / 'killed'
    killed.mkdir()
    data = source.read_bytes()
    (killed / 'killed_0.mcap').write_bytes(data[:len(data) * 2 // 3])
    assert info.main([str(killed)]) == 1
    assert 'truncated' in capsys.readouterr().err
    assert info.main(['--recover', str(killed)]) == 0
    text = capsys.readouterr().out
    assert f'Bag directory:     {killed}' in text and 'killed_0.mcap' in text
    assert repair.main([str(killed), str(tmp_path / 'repaired')]) == 0
    assert BagReader(tmp_path / 'repaired').finalised
