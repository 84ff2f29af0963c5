"""Cross-check of a log with third-party readers: what other tools will see in it."""


def decode_independently(path):
    """Messages per topic of a log, decoded by two readers that nobody here wrote.

    rosbags (strict: ``AnyReader`` checks every channel's type hash against the embedded
    definitions, ``deserialize`` checks the exact CDR length) with the ROS 2 Jazzy typestore,
    and the ``mcap`` library's indexed reader with mcap_ros2's decoder, built from the schema
    text alone. ``path`` is a bare .mcap or a rosbag2 bag directory (rosbags' rosbag2 reader).
    Both must decode every message; the counts must agree.
    """
    from pathlib import Path

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    counts = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, data in reader.messages():
            reader.deserialize(data, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    files = sorted(path.glob('*.mcap')) if path.is_dir() else [path]
    decoded = {}
    for file in files:
        with open(file, 'rb') as stream:
            for _, channel, _, _ in make_reader(
                    stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
    assert decoded == counts, (path, decoded, counts)
    return counts
