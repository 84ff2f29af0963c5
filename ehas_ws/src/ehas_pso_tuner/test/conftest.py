"""Fixtures for tests that start real ROS node processes (see ehas_pso_tuner.launcher).

Every test run gets its own ROS_DOMAIN_ID with discovery limited to localhost, the in-process
client node joins the same domain, and every process a test starts is stopped by its PID when
the test ends, pass or fail.
"""
import os

import pytest

from ehas_pso_tuner import ros_domain


@pytest.fixture(scope='session')
def ros_env():
    """Environment of the isolated ROS graph of this test run (also applied to os.environ)."""
    # A free id of its own even where the shell exported one: test graphs must meet nobody.
    env = ros_domain.isolated_ros_env(ros_domain.pick_domain_id())
    keys = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')
    saved = {key: os.environ.get(key) for key in keys}
    # The in-process client reads these at rclpy init; it must join the children's domain.
    for key in keys:
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    yield env
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(scope='session')
def ros_node(ros_env):
    """An rclpy node in its own context on the test run's domain (shared by the session).

    It is on an events executor for the whole session (``ros_node.executor``): a node must be
    spun by one executor only, and every GraphClient and test spins that one.
    """
    import rclpy
    from rclpy.context import Context
    from ehas_graph.runtime import make_executor
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('ehas_test_client', context=context,
                             start_parameter_services=False)
    executor = make_executor(context=context)
    executor.add_node(node)
    try:
        yield node
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def processes():
    """List that tests append started NodeProcess objects to; all are stopped afterwards."""
    started = []
    yield started
    for proc in reversed(started):
        proc.stop(timeout=5.0)


def _decode_independently(path):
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


@pytest.fixture(scope='session')
def decode_independently():
    """:func:`_decode_independently`: per-topic counts of a log read by rosbags and mcap_ros2."""
    return _decode_independently
