"""An isolated ROS environment for the tests of this package that start a process."""
import os

import pytest


@pytest.fixture(scope='session')
def ros_env():
    """Environment with its own ROS_DOMAIN_ID (1..101), discovery limited to localhost."""
    env = dict(os.environ)
    # Inherited from another ROS wheel venv, this marker would make ours skip its bootstrap.
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env.pop('ROS_STATIC_PEERS', None)
    env['ROS_DOMAIN_ID'] = str(1 + (os.getpid() * 7919) % 101)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env
