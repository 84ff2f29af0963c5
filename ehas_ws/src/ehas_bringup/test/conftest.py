"""Fixtures of the graph tests: the isolated ROS graph (ehas_graph.testing) and the
third-party cross-check of the logs they write (ehas_log.bag.crosscheck)."""
import pytest

from ehas_graph.testing import processes, ros_env, ros_node  # noqa: F401 (fixtures)
from ehas_log.bag import crosscheck


@pytest.fixture(scope='session')
def decode_independently():
    """:func:`ehas_log.bag.crosscheck.decode_independently`: per-topic counts of a log read by
    rosbags and mcap_ros2."""
    return crosscheck.decode_independently
