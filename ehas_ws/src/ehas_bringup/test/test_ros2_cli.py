"""The graph as users drive it: the real ``ros2`` command line (ros2cli 0.32.2, the Jazzy release).

ros2cli is built once into the test venv (conftest ``ros2cli_venv``, from
``../shared/vendor/install-ros2cli.sh``); without that folder (a clone outside this workspace)
these tests are skipped. One realtime graph in namespace ``/cli`` serves every check; the ros2
daemon started by the first command is stopped at the end (same domain id).
"""
import os
import re
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehas_bringup import launcher
from ehas_graph.testing import dump_thread_stacks
from ehas_log.bag.episode_log import write_run

COMMAND_TIMEOUT = 60.0  # s; a ros2 command takes 1-3 s here, much longer under load
NAMESPACE = 'cli'
CONTROLLER = f'/{NAMESPACE}/fuzzy_controller'
#: ros2 param waits 1 s for the node by default; a loaded machine needs longer.
WAIT = ('--timeout', '10')
#: What ros2param prints when its own participant did not discover a node's services in 5 s.
CLI_DISCOVERY_TIMEOUT = 'Wait for service timed out waiting for parameter services'


@pytest.fixture(scope='module')
def ros2(ros2cli_venv, ros_env, tmp_path_factory):
    """``ros2(*args) -> CompletedProcess`` of the real CLI on the test run's domain."""
    directory = ros2cli_venv
    # The packages as scripts/setup.sh installed them into this venv (README: ros2 run).
    cli_env = dict(ros_env, AMENT_PREFIX_PATH=sys.prefix,
                   ROS_HOME=str(tmp_path_factory.mktemp('ros_home')))

    def run(*args, timeout=COMMAND_TIMEOUT):
        def once():
            return _run_cli([str(directory / 'bin' / 'ros2-clean'), *args], cli_env, timeout,
                            tmp_path_factory.mktemp('cli_hang'))
        result = once()
        # ros2param's verbs find the node through the daemon, then discover its parameter
        # services from a new participant within a fixed 5 s (not --timeout); on an idle machine
        # that discovery once took longer (nothing was asked of the node then; dump exits 0 on
        # it). A second try still fails if the services are absent.
        if CLI_DISCOVERY_TIMEOUT in result.stderr:
            result = once()
        return result

    run.env = cli_env
    run.executable = directory / 'bin' / 'ros2-clean'
    try:
        yield run
    finally:
        run('daemon', 'stop')


#: What each verb prints once it has done its work; the process then only has to exit.
ANSWERED = {('service', 'call'): re.compile(r'^response:\n.+\n', re.M),
            ('param', 'set'): re.compile(r'^Set(ting)? parameter', re.M),
            ('param', 'get'): re.compile(r'value is: ', re.M),
            ('param', 'load'): re.compile(r'^Set parameter', re.M)}


def _run_cli(argv, env, timeout, folder):
    """``subprocess.run`` of one ros2 command, and what to do when it does not exit.

    Once (test_service_calls_run_an_episode in a CI run of 2026-12-22; 80 calls in a row did not
    repeat it) ``ros2 service call`` printed the node's response and then did not exit within
    60 s: ros2service only destroys its node and calls ``rclpy.shutdown()`` after that print, so
    the process hung in its own teardown (rclpy/Fast DDS), after the node under test had
    answered. A command that printed its verb's
    complete answer is taken as answered, with its threads' stacks (gdb) kept in ``folder`` and a
    warning; any other timeout fails with those stacks.
    """
    process = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
        return subprocess.CompletedProcess(argv, process.returncode, stdout, stderr)
    except subprocess.TimeoutExpired:
        stacks = dump_thread_stacks(process.pid, folder / f'ros2_{process.pid}_stacks.txt')
        process.kill()
        stdout, stderr = process.communicate()
    answered = ANSWERED.get(tuple(argv[1:3]))
    if answered is None or not answered.search(stdout):
        raise AssertionError(f'{argv[1:]} did not exit within {timeout} s; its stacks are in '
                             f'{stacks}; output:\n{stdout}\n{stderr}')
    warnings.warn(f'{argv[1:]} answered but did not exit within {timeout} s (stacks: {stacks})')
    return subprocess.CompletedProcess(argv, 0, stdout, stderr)


@pytest.fixture(scope='module')
def graph(ros2, ros_env, tmp_path_factory):
    """A realtime graph in /cli (its plant publishes the state continuously, for hz and echo).

    At 100 Hz instead of 1 kHz: three Python loops at 1 kHz on a loaded machine starve the
    parameter services the checks call.
    """
    processes = launcher.start_graph(tmp_path_factory.mktemp('cli_graph'), NAMESPACE, ros_env,
                                     time_mode='realtime', controller={'control_rate': 100.0},
                                     load_profile={'control_rate': 100.0},
                                     plant={'control_period': 0.01})
    try:
        launcher.wait_until(
            lambda: {f'/{NAMESPACE}/{name}' for name in ('fuzzy_controller', 'plant',
                                                         'load_profile')}
            <= set(ros2('node', 'list').stdout.split()), 120, 'ros2 node list to show the graph',
            poll=0.5, processes=processes)
        # A node is listed once its participant is discovered; its topics and services follow
        # endpoint by endpoint, seconds later on a loaded machine. The checks below read them,
        # so they wait until the daemon has every endpoint they look at.
        launcher.wait_until(_endpoints_discovered(ros2), 120,
                            'the ros2 daemon to discover the graph\'s endpoints', poll=0.5,
                            processes=processes)
        yield processes
    finally:
        for proc in reversed(processes):
            proc.stop(timeout=5.0)


def _endpoints_discovered(ros2):
    topics = {f'/{NAMESPACE}/{topic} [{kind}]' for topic, kind in (
        ('actuator/state', 'sensor_msgs/msg/JointState'),
        ('actuator/valve_command', 'sensor_msgs/msg/JointState'),
        ('scenario/reference', 'sensor_msgs/msg/JointState'),
        ('scenario/load', 'geometry_msgs/msg/WrenchStamped'))}

    def discovered():
        if not topics <= set(ros2('topic', 'list', '-t').stdout.splitlines()):
            return False
        info = ros2('node', 'info', CONTROLLER).stdout
        return (f'/{NAMESPACE}/actuator/state: sensor_msgs/msg/JointState' in info
                and f'/{NAMESPACE}/actuator/valve_command: sensor_msgs/msg/JointState' in info
                and f'{CONTROLLER}/set_parameters:' in info)
    return discovered


def _ok(result):
    assert result.returncode == 0, f'{result.args}: {result.stdout}\n{result.stderr}'
    return result.stdout


def _refused(result):
    # ros2 param set/load exit 0 when the node refuses; the reason goes to stderr.
    assert result.returncode == 0, f'{result.args}: {result.stdout}\n{result.stderr}'
    return result.stderr


def test_node_list_and_info(ros2, graph):
    text = _ok(ros2('node', 'info', CONTROLLER))
    subscribers = text.split('Subscribers:')[1].split('Publishers:')[0]
    publishers = text.split('Publishers:')[1].split('Service Servers:')[0]
    assert f'/{NAMESPACE}/actuator/state: sensor_msgs/msg/JointState' in subscribers
    assert f'/{NAMESPACE}/actuator/valve_command: sensor_msgs/msg/JointState' in publishers
    assert f'{CONTROLLER}/reset: std_srvs/srv/Trigger' in text
    assert f'{CONTROLLER}/set_parameters: rcl_interfaces/srv/SetParameters' in text


def test_topic_list_info_echo_and_hz(ros2, graph):
    topics = _ok(ros2('topic', 'list', '-t')).splitlines()
    assert f'/{NAMESPACE}/actuator/state [sensor_msgs/msg/JointState]' in topics
    assert f'/{NAMESPACE}/scenario/load [geometry_msgs/msg/WrenchStamped]' in topics
    text = _ok(ros2('topic', 'info', '-v', f'/{NAMESPACE}/scenario/reference'))
    assert 'Type: sensor_msgs/msg/JointState' in text and 'Publisher count: 1' in text
    assert 'Reliability: RELIABLE' in text and 'Durability: TRANSIENT_LOCAL' in text
    text = _ok(ros2('topic', 'echo', '--once', f'/{NAMESPACE}/actuator/state'))
    message = yaml.safe_load(text.split('---')[0])
    assert message['name'] == ['piston'] and len(message['position']) == 1
    # hz runs until stopped: its first report comes after a window of samples.
    proc = subprocess.Popen([str(ros2.executable), 'topic', 'hz', '--window', '200',
                             f'/{NAMESPACE}/actuator/state'], env=ros2.env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ''
        for line in proc.stdout:
            if 'average rate' in line:
                break
    finally:
        proc.kill()
        proc.wait()
    rate = float(re.search(r'average rate: ([0-9.]+)', line).group(1))
    # 100 Hz nominal; a loaded machine stretches the plant's wall timer, never speeds it up.
    assert 10.0 < rate < 110.0, line


def test_param_list_get_describe_set_dump_load(ros2, graph, tmp_path):
    def param(verb, *args):
        # list has no --timeout (it waits for the node itself).
        return ros2('param', verb, *(WAIT if verb != 'list' else ()), *args)

    names = _ok(param('list', CONTROLLER)).split()
    assert {'error_gain', 'error_rate_gain', 'output_gain', 'time_mode'} <= set(names)
    assert 'Double value is: 2000.0' in _ok(param('get', CONTROLLER, 'error_gain'))
    text = _ok(param('describe', CONTROLLER, 'error_gain'))
    assert 'Type: double' in text and 'Description:' in text and 'Min value:' in text
    assert 'Read only: true' in _ok(param('describe', CONTROLLER, 'time_mode'))
    text = _ok(param('describe', CONTROLLER, 'rules_file'))
    assert 'Type: string' in text and 'Read only: true' in text and 'read once at start-up' \
        in text, text
    assert 'Set parameter successful' in _ok(param('set', CONTROLLER, 'error_gain',
                                                  '2500.0'))
    # Refused values: the tool still exits 0 and prints the node's reason.
    for name, value in (('error_gain', '-1.0'), ('error_gain', 'nan'), ('time_mode', 'sim'),
                        ('rules_file', str(tmp_path / 'other.fis'))):
        text = _refused(param('set', CONTROLLER, name, value))
        assert text.startswith('Setting parameter failed'), (name, value, text)
    # Within rclpy's 1e-6 relative tolerance of the 1e6 maximum, and the realtime time base:
    # both refused by the node with its reason.
    text = _refused(param('set', CONTROLLER, 'error_gain', '1000001.0'))
    assert text.startswith('Setting parameter failed: error_gain = 1000001.0 is not allowed: '
                           'use a value in [0.0, 1000000.0]'), text
    text = _refused(param('set', CONTROLLER, 'use_sim_time', 'true'))
    assert text.startswith('Setting parameter failed: use_sim_time is read-only in realtime '
                           'mode after start'), text
    assert 'Boolean value is: False' in _ok(param('get', CONTROLLER, 'use_sim_time'))
    assert 'Double value is: 2500.0' in _ok(param('get', CONTROLLER, 'error_gain'))
    dump = yaml.safe_load(_ok(param('dump', CONTROLLER)))
    assert dump[CONTROLLER]['ros__parameters']['error_gain'] == 2500.0
    good, bad = tmp_path / 'good.yaml', tmp_path / 'bad.yaml'
    good.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'error_gain': 1800.0}}}))
    bad.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'output_gain': -3.0}}}))
    assert 'Set parameter error_gain successful' in _ok(param('load', CONTROLLER,
                                                             str(good)))
    assert 'Set parameter output_gain failed' in _refused(param('load', CONTROLLER,
                                                               str(bad)))
    assert 'Double value is: 1800.0' in _ok(param('get', CONTROLLER, 'error_gain'))
    assert 'Double value is: 0.5' in _ok(param('get', CONTROLLER, 'output_gain'))


def test_service_calls_run_an_episode(ros2, graph):
    trigger = 'std_srvs/srv/Trigger'
    assert 'success=True' in _ok(ros2('service', 'call', f'/{NAMESPACE}/plant/reset', trigger))
    status = _ok(ros2('topic', 'echo', '--once', '--field', 'data',
                      f'/{NAMESPACE}/episode/status'))
    assert '"status": "ready"' in status
    assert 'success=True' in _ok(ros2('service', 'call', f'/{NAMESPACE}/plant/start_episode',
                                      trigger))
    # A second start without a reset is refused, with the reason.
    text = _ok(ros2('service', 'call', f'/{NAMESPACE}/plant/start_episode', trigger))
    assert 'success=False' in text and "message='" in text
    assert 'success=True' in _ok(ros2('service', 'call', f'/{NAMESPACE}/plant/reset', trigger))


def test_pkg_executables_and_run_from_the_venv(ros2, tmp_path):
    executables = _ok(ros2('pkg', 'executables')).splitlines()
    for line in ('ehas_plant plant_node', 'ehas_fuzzy_controller fuzzy_controller_node',
                 'ehas_load_profile load_profile_node', 'ehas_pso_tuner tuner_node',
                 'ehas_log record', 'ehas_bringup run_graph', 'ehas_bringup demo'):
        assert line in executables
    time = np.arange(0.0, 0.01, 1e-3)
    write_run(tmp_path / 'run.mcap', time, time, time, time)
    text = _ok(ros2('run', 'ehas_log', 'info', str(tmp_path / 'run.mcap')))
    assert 'Messages:          40' in text
    assert 'No executable found' in ros2('run', 'ehas_plant', 'no_such_tool').stderr


def test_the_composed_lockstep_pair_under_ros2_run_and_ros2_param(ros2, tmp_path):
    """``ros2 run ehas_bringup lockstep_pair``: two nodes in one process, each with its own
    parameters as ``ros2 param`` sees them; SIGINT to the pair's PID gives both last words."""
    namespace = 'cli_pair'
    arguments = launcher.lockstep_pair_arguments({
        node: [launcher.config_file(node.package, node.config)]
        for node in launcher.GRAPH_NODES if node.lockstep})
    run = launcher.start_process(
        [str(ros2.executable), 'run', *launcher.LOCKSTEP_PAIR[:2], *arguments, '--ros-args', '-r',
         f'__ns:=/{namespace}', '-r', f'/clock:=/{namespace}/clock'], tmp_path / 'pair.log',
        env=ros2.env, description='ros2 run lockstep_pair')
    pair = None
    try:
        controller, plant = f'/{namespace}/fuzzy_controller', f'/{namespace}/plant'
        launcher.wait_until(lambda: {controller, plant} <= set(ros2('node', 'list').stdout.split()),
                            120, 'ros2 node list to show the pair', poll=0.5, processes=[run])
        children = Path(f'/proc/{run.pid}/task/{run.pid}/children').read_text().split()
        pair, = [int(pid) for pid in children]
        assert 'Set parameter successful' in _ok(ros2('param', 'set', *WAIT, controller,
                                                      'output_gain', '0.7'))
        assert _refused(ros2('param', 'set', *WAIT, plant, 'leakage_opening', '-1.0')
                        ).startswith('Setting parameter failed')
        assert 'Double value is: 0.7' in _ok(ros2('param', 'get', *WAIT, controller,
                                                  'output_gain'))
        assert 'Double value is: 8e-05' in _ok(ros2('param', 'get', *WAIT, plant,
                                                    'leakage_opening'))
        assert 'leakage_opening' not in _ok(ros2('param', 'list', controller)).split()
        os.kill(pair, signal.SIGINT)
        assert run.popen.wait(20) == 0
        log = run.read_log()
        assert f'[{namespace}.fuzzy_controller]: shutdown: 0 V published' in log
        assert 'Traceback' not in log
    finally:
        if pair is not None and launcher.pid_running(pair):
            os.kill(pair, signal.SIGKILL)
        run.stop(timeout=5.0)


def test_ros2_run_help_prints_the_node_usage_and_exits_0(ros2):
    """``ros2 run <package> <node> --help``: the node's usage, not a running node."""
    result = ros2('run', 'ehas_load_profile', 'load_profile_node', '--help')
    text = _ok(result)
    assert text.startswith('load_profile_node: ')
    installed = Path(ros2.env['AMENT_PREFIX_PATH']) / 'share' / 'ehas_load_profile' / 'config'
    assert f'--ros-args --params-file {installed / "load_profile_node.yaml"}' in text
    assert '  scenario (string) = ' in text and 'ready' not in result.stderr


@pytest.mark.parametrize('printed, answered', [('response:\nstd_srvs.srv.Trigger_Response()\n',
                                                True), ('waiting for service\n', False)])
def test_a_command_that_does_not_exit_counts_only_if_it_answered(tmp_path, printed, answered):
    command = tmp_path / 'fake-ros2'
    command.write_text(f'#!{sys.executable}\nimport time\nprint({printed!r}, flush=True)\n'
                       'time.sleep(60)\n')
    command.chmod(0o755)
    argv = [str(command), 'service', 'call', '/x', 'std_srvs/srv/Trigger']
    if answered:
        with pytest.warns(UserWarning, match='answered but did not exit'):
            result = _run_cli(argv, dict(os.environ), 2.0, tmp_path)
        assert result.returncode == 0 and result.stdout == printed + '\n'
    else:
        with pytest.raises(AssertionError, match='did not exit within 2.0 s'):
            _run_cli(argv, dict(os.environ), 2.0, tmp_path)
    assert list(tmp_path.glob('ros2_*_stacks.txt'))
