"""Fixtures of the log tests: an isolated ROS graph for the tools that publish
(ehas_graph.testing) and the third-party cross-check of the logs (ehas_log.bag.crosscheck)."""
import pytest

from ehas_graph.testing import ros_env  # noqa: F401 (fixtures)
from ehas_log.bag import crosscheck


@pytest.fixture(scope='session')
def decode_independently():
    """:func:`ehas_log.bag.crosscheck.decode_independently`: per-topic counts of a log read by
    rosbags and mcap_ros2."""
    return crosscheck.decode_independently
