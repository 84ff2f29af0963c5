"""Fixtures of the graph tests: the isolated ROS graph (ehas_graph.testing), the real ros2cli
and launch built from ../shared/vendor, and the third-party cross-check of the logs they write
(ehas_log.bag.crosscheck)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ehas_bringup import launcher
from ehas_log.bag import BagReader
from ehas_log.errors import LogError
from ehas_bringup.run_graph import STARTED
from ehas_graph.testing import processes, ros_env, ros_node  # noqa: F401 (fixtures)
from ehas_log.bag import crosscheck

REPO = Path(__file__).resolve().parents[4]
VENDOR = REPO.parent / 'shared' / 'vendor'
INSTALL_SCRIPT = VENDOR / 'install-ros2cli.sh'
BUILD_TIMEOUT = 900.0  # s; about 90 s on an idle machine


def pytest_configure(config):
    config.addinivalue_line(
        'markers', 'serial: realtime timing or a machine load of its own; scripts/test.sh runs '
        'these after the others, one at a time, with nothing else of the suite beside them')


@pytest.fixture(scope='session')
def decode_independently():
    """:func:`ehas_log.bag.crosscheck.decode_independently`: per-topic counts of a log read by
    rosbags and mcap_ros2."""
    return crosscheck.decode_independently


@pytest.fixture(scope='session')
def ros2cli_venv():
    """The venv with the real ros2cli 0.32.2, launch 3.4.3 and launch_ros 0.26.6 (the Jazzy
    releases), built once by ``scripts/ros2cli_venv.sh`` from ``../shared/vendor`` (scripts/test.sh
    starts it beside setup.sh, so a fresh clone's tests find it built; about 1 min otherwise,
    then a check of a second or two); the tests that use it skip where that folder is absent (a
    clone outside this workspace)."""
    if not INSTALL_SCRIPT.is_file():
        pytest.skip(f'{INSTALL_SCRIPT} is absent (a clone outside the workspace): the real ros2 '
                    'CLI and launch cannot be built, so these checks are skipped')
    build = subprocess.run(['bash', str(REPO / 'scripts' / 'ros2cli_venv.sh'), sys.executable],
                           capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    return Path(build.stdout.strip())


@pytest.fixture(scope='session')
def run_reaping():
    """``run(argv, env, timeout) -> CompletedProcess`` of a command that starts graph nodes
    through run_graph (``scripts/run_sim.sh``): on a timeout the nodes it reported started are
    killed by PID before the error propagates, since they run in sessions of their own and
    outlive a killed script."""
    def run(argv, env, timeout):
        try:
            return subprocess.run([str(arg) for arg in argv], env=env, capture_output=True,
                                  text=True, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            output = exc.stdout.decode() if isinstance(exc.stdout, bytes) else exc.stdout or ''
            for _, pid in STARTED.findall(output):
                if launcher.pid_running(int(pid)):
                    os.kill(int(pid), signal.SIGKILL)
            raise
    return run


def _recorded_count(recording, topic):
    """Messages of ``topic`` in what the running recorder has flushed so far (0 before that)."""
    files = sorted(Path(recording).glob('*.mcap')) if Path(recording).is_dir() else [recording]
    try:
        return sum(BagReader(path, recover=True).message_counts.get(topic, 0) for path in files)
    except (LogError, OSError):
        return 0


def _warm_up_until_recorded(client, recording, topic, recorder, tries=10):
    """Run 0.2 s warm-up episodes of ``client`` until ``recording`` holds ``topic``.

    A recorder's subscription is matched by each writer at the writer's own pace (DDS
    discovery) and a volatile sample sent before that is not delivered, as with ``ros2 bag
    record``: on a loaded machine the match took longer than a fixed warm-up. The recorder
    flushes at least once a second (``IDLE_FLUSH_PERIOD``), so its file shows the match.
    """
    for _ in range(tries):
        client.run_episode(0.2)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            assert recorder.is_running(), recorder.read_log()[-3000:]
            if _recorded_count(recording, topic):
                return
            time.sleep(0.1)
    raise AssertionError(f'the recorder recorded no {topic} in {tries} warm-up episodes; its '
                         f'log:\n{recorder.read_log()[-3000:]}')


@pytest.fixture(scope='session')
def warm_up_until_recorded():
    """:func:`_warm_up_until_recorded`: ``(client, recording, topic, recorder)``."""
    return _warm_up_until_recorded


@pytest.fixture(scope='module')
def context(ros_env):
    """An rclpy context of its own on the test session's domain, for nodes made in this process
    (test_node_graph, test_plant_ticks)."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    yield context
    rclpy.try_shutdown(context=context)
