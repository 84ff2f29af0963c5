"""The launch files under the real ``ros2 launch`` (launch 3.4.3, launch_ros 0.26.6, ros2launch).

``ros2 launch`` runs in the vendored venv (conftest ``ros2cli_venv``; skipped where
``../shared/vendor`` is absent) and starts the nodes of this venv, as a user's shell would:
``AMENT_PREFIX_PATH`` is this venv (scripts/setup.sh installs ``share/<pkg>/launch`` as colcon
does, so ``ros2 launch ehas_bringup <file>`` finds the file by package name), ``PYTHONPATH`` the
packages' sources (the launch files import ``ehas_bringup``). Every launch runs on the test
run's isolated domain in a namespace of its own and in a process group of its own; it is stopped
by SIGINT to that group, as a terminal's Ctrl-C sends it, and its group is killed at the end of
the test.

``sim_composed.launch.py`` is tested with launch_pytest, the ROS 2 convention for launch tests:
``test_launch_pytest.py``, run here in the vendored venv, where launch is importable (it is not
on PyPI, so that module skips in this venv), with Jazzy's pytest 7.4.4 first on its path
(launch_pytest 3.4.3 does not load under pytest 8.4 or later; installed once beside the
vendored venv, skipped where it cannot be). The other files run under ``ros2 launch`` as a user
runs them, with ``--show-args``, bad values, an episode through the services and SIGINT.
"""
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ehas_bringup import launcher
from ehas_graph.testing import dump_thread_stacks, transports_of
from ehas_load_profile.scenario import SCENARIO_NAMES
from ehas_pso_tuner.graph.client import GraphClient
from ehas_pso_tuner.outputs import controller_parameters_text

SOURCE_SPACE = Path(__file__).resolve().parents[2]
LAUNCH_FILES = sorted(path.name for path in (SOURCE_SPACE / 'ehas_bringup' / 'launch').glob(
    '*.launch.py'))
COMMAND_TIMEOUT = 60.0   # s; --show-args takes about 2 s here
START_TIMEOUT = 120.0    # s; the plant's numba kernels load in 5-15 s on a loaded machine
STOP_TIMEOUT = 30.0      # s
ERROR_LINE = '[ERROR] [launch]: Caught exception in launch (see debug for traceback): '
#: Jazzy's pytest (Ubuntu 24.04's python3-pytest) and what it needs beside the vendored venv's
#: packages, for launch_pytest 3.4.3.
JAZZY_PYTEST = ('pytest==7.4.4', 'pluggy==1.5.0', 'iniconfig==2.0.0')
#: Arguments of every launch file, and the further ones of some.
COMMON_ARGUMENTS = ['namespace', 'params_file', 'error_gain', 'error_rate_gain', 'output_gain',
                    'leakage_opening', 'scenario', 'log_level']


@pytest.fixture(scope='module')
def launch_env(ros2cli_venv, ros_env, tmp_path_factory):
    """Environment of ``ros2 launch``: the test run's domain, this venv's packages."""
    sources = sorted(str(path.parent) for path in SOURCE_SPACE.glob('*/package.xml'))
    env = dict(ros_env, AMENT_PREFIX_PATH=sys.prefix, PYTHONPATH=os.pathsep.join(sources),
               ROS_HOME=str(tmp_path_factory.mktemp('ros_home')))
    env.pop('ROS_LOG_DIR', None)
    env.pop('LD_LIBRARY_PATH', None)
    return env


@pytest.fixture(scope='module')
def ros2(ros2cli_venv):
    """The real ``ros2`` command (its wrapper without the ROS wheels' bootstrap variables)."""
    return str(ros2cli_venv / 'bin' / 'ros2-clean')


@pytest.fixture(scope='module')
def jazzy_pytest(ros2cli_venv, tmp_path_factory):
    """A folder with :data:`JAZZY_PYTEST`, installed once beside the vendored venv."""
    directory = Path(sys.prefix) / 'launch-pytest-7.4.4'
    if not (directory / 'pytest').is_dir():
        staging = tmp_path_factory.mktemp('jazzy_pytest')
        result = subprocess.run([str(ros2cli_venv / 'bin' / 'python'), '-m', 'pip', 'install',
                                 '-q', '--no-deps', '--target', str(staging), *JAZZY_PYTEST],
                                capture_output=True, text=True, timeout=COMMAND_TIMEOUT * 5)
        if result.returncode != 0:
            pytest.skip(f'{" ".join(JAZZY_PYTEST)} could not be installed for launch_pytest '
                        f'3.4.3 (which does not load under pytest >= 8.4): {result.stderr[-500:]}')
        # Whole or not at all: a folder left half-written would pass the check above.
        os.rename(staging, directory)
    return directory


class RosLaunch(launcher.NodeProcess):
    """``ros2 launch`` in a session of its own: stopped by SIGINT to its process group (Ctrl-C),
    the group killed after that (nothing of it may outlive the test)."""

    def stop(self, timeout=STOP_TIMEOUT):
        try:
            return super().stop(timeout)
        finally:
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def wait_for(self, text, timeout=START_TIMEOUT, count=1):
        """Wait until ``text`` is ``count`` times in the output; return the output."""
        return launcher.wait_until(lambda: self.read_log().count(text) >= count and
                                   self.read_log(), timeout, f'{text!r} from {self.description}',
                                   poll=0.2, processes=[self])


def start_group(argv, log_path, env, description):
    """Start ``argv`` in a session of its own (launcher.start_process); a :class:`RosLaunch`."""
    proc = launcher.start_process(argv, log_path, env=env, description=description)
    return RosLaunch(proc.popen, proc.log_path, proc.description)


def ros2_launch(ros2, env, log_path, *arguments):
    """Start ``ros2 launch ehas_bringup <arguments>``; a :class:`RosLaunch`."""
    argv = [ros2, 'launch', 'ehas_bringup', *arguments]
    return start_group(argv, log_path, env, ' '.join(argv[1:4]))


def run_all(ros2, env, commands, timeout=START_TIMEOUT):
    """Run ``ros2 launch ehas_bringup <command>`` for each command at once (each in a group of
    its own); return ``[(returncode, output)]`` in order."""
    started = [subprocess.Popen([ros2, 'launch', 'ehas_bringup', *command],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, text=True, start_new_session=True)
               for command in commands]
    results = []
    try:
        for proc in started:
            output, _ = proc.communicate(timeout=timeout)
            results.append((proc.returncode, output))
    finally:
        for proc in started:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    return results


def graph_names(ros_node):
    """Fully qualified names of the nodes the test client sees."""
    return {f"{namespace.rstrip('/')}/{name}"
            for name, namespace in ros_node.get_node_names_and_namespaces()}


def stop_cleanly(launch, controllers=1):
    """Ctrl-C: SIGINT to the group of ``ros2 launch`` and its nodes, as a terminal sends it; exit
    code 0, each controller's final 0 V, every node clean.

    Not to the PID of ``ros2 launch`` alone: launch 3.4.3 sometimes never handled that one (six
    stops in three suite runs at load 6-13 on 2026-12-22; its stacks then: the main thread in
    ``epoll_wait`` without a timeout, the child watchers in ``waitpid``, nothing logged in 30 s).
    Its AsyncSafeSignalManager learns of a signal only from the wakeup fd, while Python's default
    SIGINT handler raises KeyboardInterrupt wherever the main thread is; we did not trace which
    of the two loses it. With the group signalled the nodes stop on their own SIGINT and launch
    ends when they have.
    """
    os.killpg(launch.pid, signal.SIGINT)
    try:
        status = launch.popen.wait(STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        stacks = dump_thread_stacks(launch.pid, launch.log_path.with_suffix('.stacks.txt'))
        raise AssertionError(f'ros2 launch did not stop within {STOP_TIMEOUT} s of SIGINT; its '
                             f'stacks are in {stacks}; log:\n{launch.read_log()[-4000:]}')
    assert status == 0, launch.read_log()[-4000:]
    output = launch.read_log()
    assert output.count('shutdown: 0 V published') == controllers, output[-4000:]
    started = len(re.findall(r'process started with pid', output))
    assert output.count('process has finished cleanly') == started, output[-4000:]
    assert 'Traceback' not in output and 'exited with code' not in output
    return output


def test_show_args_lists_every_argument_with_its_description(ros2, launch_env):
    results = run_all(ros2, launch_env, [[name, '--show-args'] for name in LAUNCH_FILES],
                      COMMAND_TIMEOUT)
    for name, (returncode, output) in zip(LAUNCH_FILES, results):
        assert returncode == 0, output
        listed = re.findall(r"^    '(\w+)':\n        (.+)\n        \(default: '(.*)'\)$", output,
                            re.MULTILINE)
        expected = [argument for argument in COMMON_ARGUMENTS
                    if not (name == 'driver_graph.launch.py' and argument == 'leakage_opening')]
        if name == 'copies.launch.py':
            expected = ['copies', 'time_mode', 'composed', *expected]
        assert [argument for argument, _, _ in listed] == expected, output
        assert all(len(description) > 20 for _, description, _ in listed), output


def test_a_bad_value_stops_the_launch_with_one_line(ros2, launch_env, tmp_path):
    misspelt = tmp_path / 'misspelt.yaml'
    misspelt.write_text('/**:\n  ros__parameters:\n    error_gian: 3000.0\n')
    cases = [
        (['sim_graph.launch.py', 'error_gain:=abc'],
         "error_gain:=abc is not allowed: use a finite number (1/m)"),
        (['sim_composed.launch.py', 'scenario:=digger.csv'],
         f"scenario:=digger.csv is not allowed: use one of {list(SCENARIO_NAMES)} or the path of"),
        (['realtime_graph.launch.py', 'log_level:=loud'], 'log_level:=loud is not allowed'),
        (['driver_graph.launch.py', f'params_file:={tmp_path / "none.yaml"}'],
         f'params_file:={tmp_path / "none.yaml"} does not exist'),
        (['copies.launch.py', f'params_file:={misspelt}'],
         f"params_file:={misspelt} sets ['error_gian'], which no node it applies to declares; "
         "the nodes' parameters: fuzzy_controller: ['arming_ramp_rate', "),
        (['copies.launch.py', 'copies:=two'], 'copies:=two is not allowed'),
        # In range is for the node to say: its refusal, then the launch's line naming it.
        (['sim_graph.launch.py', 'namespace:=lt_refused', 'error_gain:=-1'],
         'fuzzy_controller_node-1 exited with code 1: the graph is stopped'),
    ]
    results = run_all(ros2, launch_env, [command for command, _ in cases])
    for (command, message), (returncode, output) in zip(cases, results):
        assert returncode == 1, (command, output)
        errors = [line for line in output.splitlines() if line.startswith('[ERROR] [launch]')]
        assert len(errors) == 1 and errors[0].startswith(ERROR_LINE + message), (command, output)
        assert 'Traceback' not in output, (command, output)
        if 'error_gain:=-1' in command:
            assert ('[fuzzy_controller_node-1] fuzzy_controller: Invalid parameter value (-1.0) '
                    'for parameter. Reason: Parameter error_gain out of range Min: 0.0, Max: '
                    '1000000.0') in output
        else:
            assert 'process started' not in output, (command, output)


def test_sim_graph_runs_an_episode_with_the_launch_arguments_and_stops_on_sigint(
        ros2, launch_env, ros_node, processes, tmp_path):
    gains = tmp_path / 'best_gains.yaml'
    gains.write_text(controller_parameters_text((3000.0, 12.5, 0.8)))
    launch = ros2_launch(ros2, launch_env, tmp_path / 'launch.log', 'sim_graph.launch.py',
                         'namespace:=lt_sim', f'params_file:={gains}', 'error_gain:=4898.6',
                         'leakage_opening:=235e-5', 'log_level:=info')
    processes.append(launch)
    client = GraphClient(ros_node, 'lt_sim', timeout=30.0)
    try:
        client.wait_for_graph(START_TIMEOUT)
        # KI from the command line wins over the file's; KP and KU come from the file.
        assert client.get_gains() == (4898.6, 12.5, 0.8)
        assert client.get_parameters('plant', ['leakage_opening']) == {
            'leakage_opening': 235e-5}
        episode = client.run_episode(0.3)
        assert episode.status == 'completed' and len(episode.time) == 300
    finally:
        client.close()
    output = stop_cleanly(launch)
    assert '[lt_sim.plant]: plant ready (sim mode, X0 = 0.00235 m' in output


def _children(pid):
    """PIDs of the processes whose parent is ``pid``."""
    children = []
    for entry in os.listdir('/proc'):
        try:
            with open(f'/proc/{entry}/stat') as stream:
                stat = stream.read()
        except (OSError, ValueError):
            continue   # not a process, or it ended meanwhile
        if int(stat[stat.rindex(')') + 2:].split()[1]) == pid:
            children.append(int(entry))
    return children


@pytest.mark.serial  # realtime timing: run alone (scripts/test.sh)
def test_realtime_driver_and_copies_start_their_nodes_and_stop_on_sigint(
        ros2, launch_env, ros_node, processes, tmp_path):
    # At 100 Hz and normal scheduling: Python loops at 1 kHz under SCHED_FIFO would starve the
    # shared machine. The names go to the nodes that declare them.
    realtime = tmp_path / 'realtime.yaml'
    realtime.write_text('/**:\n  ros__parameters:\n    control_rate: 100.0\n'
                        '    control_period: 0.01\n    realtime_priority: 0\n')
    driver = tmp_path / 'driver.yaml'
    driver.write_text('/**:\n  ros__parameters:\n    control_rate: 100.0\n'
                      '    realtime_priority: 0\n')
    launches = {
        'lt_rt': ros2_launch(ros2, launch_env, tmp_path / 'realtime.log',
                             'realtime_graph.launch.py', 'namespace:=lt_rt',
                             f'params_file:={realtime}'),
        'lt_drv': ros2_launch(ros2, launch_env, tmp_path / 'driver.log',
                              'driver_graph.launch.py', 'namespace:=lt_drv',
                              f'params_file:={driver}'),
        'lt_cp': ros2_launch(ros2, launch_env, tmp_path / 'copies.log', 'copies.launch.py',
                             'namespace:=lt_cp', 'copies:=2', 'composed:=true'),
    }
    processes.extend(launches.values())
    expected = {'/lt_rt/fuzzy_controller', '/lt_rt/load_profile', '/lt_rt/plant',
                '/lt_drv/fuzzy_controller', '/lt_drv/load_profile',
                *(f'/lt_cp/copy{k}/{node}' for k in (1, 2)
                  for node in ('fuzzy_controller', 'load_profile', 'plant'))}
    launcher.wait_until(lambda: expected <= graph_names(ros_node), START_TIMEOUT,
                        f'the nodes {sorted(expected)}', poll=0.5,
                        processes=list(launches.values()))
    assert not {name for name in graph_names(ros_node) if name.startswith('/lt_drv/')} - expected
    # Realtime nodes on the loopback-UDP profile, without shared memory; sim nodes keep it.
    for namespace, launch in launches.items():
        for pid in _children(launch.pid):
            segments, addresses = transports_of(pid)
            if namespace == 'lt_cp':
                assert segments, (namespace, pid)
            else:
                assert (segments, addresses) == ([], ['127.0.0.1']), (namespace, pid)
    for namespace, launch in launches.items():
        output = stop_cleanly(launch, controllers=2 if namespace == 'lt_cp' else 1)
        if namespace == 'lt_cp':   # a load profile and a lockstep pair per copy
            assert re.findall(r'\[(\w+)-\d\]: process started', output) == [
                'load_profile_node', 'lockstep_pair'] * 2
        else:
            assert output.count('ready (realtime mode') == 3 if namespace == 'lt_rt' else 2


def test_launch_pytest_runs_the_composed_graph(launch_env, ros2cli_venv, jazzy_pytest, processes,
                                               tmp_path):
    """test_launch_pytest.py in the vendored venv, where launch_pytest's plugin loads."""
    env = dict(launch_env, EHAS_LAUNCH_TEST_NAMESPACE='lt_pytest',
               PYTHONPATH=os.pathsep.join([str(jazzy_pytest), launch_env['PYTHONPATH']]))
    run = start_group([str(ros2cli_venv / 'bin' / 'python'), '-m', 'pytest', '--noconftest', '-p',
                       'no:cacheprovider', '-q', '--rootdir', str(tmp_path), '-c', os.devnull,
                       str(Path(__file__).with_name('test_launch_pytest.py'))],
                      tmp_path / 'pytest.log', env, 'launch_pytest')
    processes.append(run)
    try:
        run.popen.wait(START_TIMEOUT + 2 * STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f'launch_pytest did not finish: {run.read_log()[-4000:]}')
    report = run.read_log()[-6000:]
    assert run.popen.returncode == 0, report
    assert re.search(r'\b1 passed\b', report), report


def test_the_launch_file_checks_pass_in_the_real_framework(launch_env, ros2cli_venv,
                                                          jazzy_pytest, tmp_path):
    """test_launch.py in the vendored venv: there its real-framework tests run instead of the
    stand-ins (each launch file's description built and executed by launch 3.4.3)."""
    env = dict(launch_env, PYTHONPATH=os.pathsep.join([str(jazzy_pytest),
                                                       launch_env['PYTHONPATH']]))
    result = subprocess.run([str(ros2cli_venv / 'bin' / 'python'), '-m', 'pytest', '--noconftest',
                             '-p', 'no:cacheprovider', '-v', '--rootdir', str(tmp_path), '-c',
                             os.devnull, str(Path(__file__).with_name('test_launch.py'))],
                            env=env, capture_output=True, text=True, timeout=COMMAND_TIMEOUT)
    report = result.stdout[-6000:] + result.stderr[-2000:]
    assert result.returncode == 0 and not re.search(r'\b(FAILED|ERROR)\b', result.stdout), report
    for name in LAUNCH_FILES:
        assert f'test_launch_file_loads_in_the_real_framework[{name}] PASSED' in result.stdout, \
            report
