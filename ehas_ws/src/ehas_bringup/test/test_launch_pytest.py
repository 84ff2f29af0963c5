"""``sim_composed.launch.py`` under launch_pytest, the ROS 2 convention for launch tests.

The launch description includes the installed launch file by package name (``FindPackageShare``)
with launch arguments, on an isolated domain; the test waits for the nodes' ready lines (they
state the KI and X0 the arguments gave), sees the nodes from an rclpy participant of its own,
and after launch_pytest's shutdown (SIGINT to the processes) checks the controller's final 0 V
and the exit codes.

launch_pytest is part of launch, which is not on PyPI: the module skips in the project venv.
``test_ros2_launch.py`` runs it in the vendored venv of ``../shared/vendor`` (launch 3.4.3,
launch_ros 0.26.6), ``python -m pytest --noconftest test_launch_pytest.py``, with the project's
packages on ``PYTHONPATH`` and their install on ``AMENT_PREFIX_PATH``; a ROS 2 Jazzy install runs
it as it is. With Jazzy's pytest (7.4.4, Ubuntu 24.04's): launch_pytest 3.4.3 does not load
under the pytest of the vendored venv (9.2) or any from 8.4 on, which replaced the fixture
attribute it reads (``_pytestfixturefunction``), and launch_testing's plugin declares a hook
argument that pytest 9 removed; so test_ros2_launch.py puts pytest 7.4.4 before it.
"""
import os
import threading
import time

import pytest

launch_pytest = pytest.importorskip(
    'launch_pytest', reason='launch_pytest is not importable here (launch is not on PyPI); '
    'test_ros2_launch.py runs this module in the vendored venv of ../shared/vendor')

from launch import LaunchDescription  # noqa: E402 (after the skip)
from launch.actions import IncludeLaunchDescription, RegisterEventHandler, \
    SetEnvironmentVariable  # noqa: E402
from launch.event_handlers import OnProcessExit, OnProcessIO  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
from launch.substitutions import PathJoinSubstitution  # noqa: E402
from launch_ros.substitutions import FindPackageShare  # noqa: E402

from ehas_graph.ros_domain import isolated_ros_env  # noqa: E402

#: The domain of the test run when it gives one (test_ros2_launch.py), else a free one.
ENV = isolated_ros_env()
NAMESPACE = os.environ.get('EHAS_LAUNCH_TEST_NAMESPACE', 'launch_pytest')
TIMEOUT = 120.0   # s; the plant's numba kernels load in 5-15 s on a loaded machine


class Record:
    """What the launched processes wrote and how they exited (filled by the event handlers,
    read by the test's thread)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._text = []
        self.exit_codes = {}

    def output(self, event):
        with self._lock:
            self._text.append(event.text.decode(errors='replace'))

    def exited(self, event, context):
        with self._lock:
            self.exit_codes[event.action.name] = event.returncode

    def text(self):
        with self._lock:
            return ''.join(self._text)

    def wait_for(self, fragment, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while fragment not in self.text():
            assert time.monotonic() < deadline, f'no {fragment!r} in:\n{self.text()[-4000:]}'
            time.sleep(0.2)


@pytest.fixture
def record():
    return Record()


@launch_pytest.fixture
def composed_graph(record):
    return LaunchDescription([
        SetEnvironmentVariable('ROS_DOMAIN_ID', ENV['ROS_DOMAIN_ID']),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),
        RegisterEventHandler(OnProcessIO(on_stdout=record.output, on_stderr=record.output)),
        RegisterEventHandler(OnProcessExit(on_exit=record.exited)),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(PathJoinSubstitution(
                [FindPackageShare('ehas_bringup'), 'launch', 'sim_composed.launch.py'])),
            launch_arguments={'namespace': NAMESPACE, 'error_gain': '4898.6',
                              'leakage_opening': '235e-5'}.items()),
        launch_pytest.actions.ReadyToTest(),
    ])


def graph_names(expected, monkeypatch):
    """The node names an rclpy participant of the test sees, once ``expected`` are among them."""
    import rclpy
    from rclpy.context import Context
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context, domain_id=int(ENV['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('launch_pytest_probe', context=context,
                                 start_parameter_services=False)
        try:
            deadline = time.monotonic() + TIMEOUT
            while True:
                names = {f"{namespace.rstrip('/')}/{name}"
                         for name, namespace in node.get_node_names_and_namespaces()}
                if expected <= names or time.monotonic() > deadline:
                    return names
                time.sleep(0.2)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.launch(fixture=composed_graph)
def test_the_composed_graph_runs_with_its_arguments_and_stops_cleanly(record, monkeypatch):
    record.wait_for(f'[{NAMESPACE}.fuzzy_controller]: fuzzy controller ready (sim mode, '
                    'KI=4898.6, KP=10.0, KU=0.5')
    record.wait_for(f'[{NAMESPACE}.plant]: plant ready (sim mode, X0 = 0.00235 m')
    record.wait_for(f'[{NAMESPACE}.load_profile]: load profile ready (sim mode')
    expected = {f'/{NAMESPACE}/{name}' for name in ('fuzzy_controller', 'plant', 'load_profile')}
    names = graph_names(expected, monkeypatch)
    assert expected <= names, names
    yield
    # After launch_pytest's shutdown: SIGINT to every process.
    assert record.exit_codes == {'load_profile_node-1': 0, 'lockstep_pair-2': 0}, record.text()
    assert record.text().count('shutdown: 0 V published') == 1, record.text()
    assert 'Traceback' not in record.text()
