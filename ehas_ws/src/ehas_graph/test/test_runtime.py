"""run_node (the main() of every node): frozen start-up objects, one shutdown path."""
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip('rclpy')

_RUN_NODE_PROBE = '''
import gc, os, signal, sys
from ehas_graph.runtime import run_node
import rclpy.node

def make_node():
    node = rclpy.node.Node('probe')
    def first_tick():
        # What the node's callbacks run with: the start-up objects frozen, out of collections.
        print('frozen', gc.get_freeze_count(), flush=True)
        os.kill(os.getpid(), signal.SIGTERM)
    node.create_timer(0.01, first_tick)
    return node

def on_shutdown(node):
    print('shutdown with a valid context', node.context.ok(), flush=True)

sys.exit(run_node('probe', make_node, (), on_shutdown))
'''


def test_run_node_freezes_start_up_objects_and_shuts_down_once_on_sigterm(ros_env):
    # A full collection of a node process's start-up objects takes 60-80 ms here: a stalled
    # control period unless they are frozen before the executor starts.
    result = subprocess.run([sys.executable, '-c', _RUN_NODE_PROBE], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    frozen = int(result.stdout.split('frozen', 1)[1].split()[0])
    assert frozen > 10000
    assert result.stdout.count('shutdown with a valid context True') == 1, result.stdout


def test_run_node_reports_a_configuration_error_with_status_1(ros_env):
    probe = ('import sys\nfrom ehas_graph.runtime import run_node\n'
             'def make_node():\n    raise ValueError("gain = -1 is not allowed")\n'
             'sys.exit(run_node("probe", make_node, (ValueError,)))\n')
    result = subprocess.run([sys.executable, '-c', probe], env=ros_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 1
    assert 'probe: gain = -1 is not allowed' in result.stderr


_RUN_NODES_PROBE = '''
import os, signal, sys
from ehas_graph.runtime import HostedNode, run_nodes
import rclpy.node

def make(name, stop=False):
    def make_node():
        node = rclpy.node.Node(name)
        if stop:
            node.create_timer(0.01, lambda: os.kill(os.getpid(), signal.SIGINT))
        return node
    return make_node

def failing(node):
    print('last words of', node.get_name(), flush=True)
    raise RuntimeError('last words failed')

def speaking(node):
    print('last words of', node.get_name(), node.context.ok(), flush=True)

sys.exit(run_nodes('probe', [HostedNode(make('first'), failing, []),
                             HostedNode(make('second', stop=True), speaking, [])], ()))
'''


def test_run_nodes_lets_every_node_say_its_last_words_even_after_one_fails(ros_env):
    result = subprocess.run([sys.executable, '-c', _RUN_NODES_PROBE], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    lines = result.stdout.splitlines()
    assert lines == ['last words of first', 'last words of second True'], result.stderr
    # The first failure is raised after all last words: a fault, not a clean exit.
    assert result.returncode != 0
    assert 'last words failed' in result.stderr


_REPEATED_SIGINT_PROBE = '''
import os, signal, sys, threading, time
from ehas_graph.runtime import run_node
import rclpy.node

def keep_interrupting():
    # A terminal's Ctrl-C and ros2 launch's own SIGINT, and more: until the process is gone.
    while True:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.0005)

def make_node():
    node = rclpy.node.Node('probe')
    node.create_timer(0.01, lambda: threading.Thread(target=keep_interrupting,
                                                     daemon=True).start())
    return node

def on_shutdown(node):
    print('last words', node.context.ok(), flush=True)

status = run_node('probe', make_node, (), on_shutdown)
time.sleep(0.2)   # the process's own teardown after the nodes ended, under the signals
print('exit', status, flush=True)
sys.exit(status)
'''


def test_repeated_sigint_while_a_node_stops_ends_it_cleanly_once(ros_env):
    # Under ros2 launch in a terminal a node gets two SIGINTs; the second, after the stop
    # handler was gone, raised KeyboardInterrupt inside the executor's destructor: abort, -6.
    result = subprocess.run([sys.executable, '-c', _REPEATED_SIGINT_PROBE], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.splitlines() == ['last words True', 'exit 0'], result.stderr[-3000:]
    assert 'Traceback' not in result.stderr and 'KeyboardInterrupt' not in result.stderr


class _DeclaredNode:
    """What undeclared_parameters_error asks of a node: its name and declared parameters
    (``parameters``: name -> value, whose type is the declared type)."""

    def __init__(self, name, parameters):
        self._name = name
        self._parameters = parameters

    def get_fully_qualified_name(self):
        return self._name

    def has_parameter(self, name):
        return name in self._parameters

    def get_parameter(self, name):
        from rclpy.parameter import Parameter
        return Parameter(name, value=self._parameters[name])

    def list_parameters(self, prefixes, depth):
        return type('Listed', (), {'names': list(self._parameters)})()


@pytest.mark.parametrize('text, fragment', [
    ('/**:\n  ros__parameters: {gain: 1.0}\n', None),
    ('/g1/plant:\n  ros__parameters: {gain: 1.0}\n', None),
    ('g1:\n  plant:\n    ros__parameters: {gain: 1.0}\n', None),
    ('/*/plant:\n  ros__parameters: {gain: 1.0}\n', None),
    ('/**:\n  ros__parameters: {gian: 1.0}\n', "sets ['gian'], which node /g1/plant does not"),
    ('/**:\n  ros__parameters: {gain: {inner: 1}}\n', "sets ['gain.inner']"),
    ('plant_node:\n  ros__parameters: {gain: 1.0}\n',
     "has no section for node /g1/plant (it has ['/plant_node']): use \"/g1/plant:\" or"),
    ('/g2/plant:\n  ros__parameters: {gain: 1.0}\n', 'has no section for node /g1/plant'),
    # As rcl reads it: a name without a namespace is /plant, not /g1/plant.
    ('plant:\n  ros__parameters: {gain: 1.0}\n', "(it has ['/plant'])"),
], ids=['wildcard', 'full name', 'nested namespace', 'one-token wildcard',
        'misspelt', 'nested name', 'other node', 'other namespace',
        'name without namespace'])
def test_params_file_names_that_do_not_fit_the_node_are_named(tmp_path, text, fragment):
    from ehas_graph.node_arguments import undeclared_parameters_error
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    node = _DeclaredNode('/g1/plant', {'gain': 1.0, 'use_sim_time': False})
    message = undeclared_parameters_error(node, ['plant_node', '--ros-args', '--params-file',
                                                 str(path)])
    if fragment is None:
        assert message is None
    else:
        assert message.startswith(f'--params-file {str(path)!r} ') and fragment in message
        assert "its parameters: ['gain', 'use_sim_time']" in message or 'no section' in message


@pytest.mark.parametrize('value, given', [
    ('8e-5', None), ('-1.5E+3', None), ('.inf', None), ('nan', None), ('abc', 'STRING'),
    ("'1.0'", 'STRING'), ('!!str 1.0', 'STRING'), ('3', 'INTEGER'), ('0x10', 'INTEGER'),
    ('on', 'BOOL'), ('[1.0, 2.0]', 'DOUBLE_ARRAY'),
])
def test_a_file_value_is_typed_as_rcl_types_it(tmp_path, value, given):
    # Checked in every file, since rcl's merge of several files would hide a wrong type.
    from ehas_graph.node_arguments import undeclared_parameters_error
    path = tmp_path / 'params.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    gain: {value}\n    flag: yes\n'
                    f'    count: 010\n    names: [a, "b"]\n')
    node = _DeclaredNode('/plant', {'gain': 1.0, 'flag': False, 'count': 2, 'names': ['x']})
    message = undeclared_parameters_error(node, ['--ros-args', '--params-file', str(path)])
    if given is None:
        assert message is None
    else:
        assert message.startswith(f'--params-file {str(path)!r} sets gain to ')
        assert message.endswith(f'(type {given}), which node /plant declares as DOUBLE: give a '
                                'DOUBLE value')


@pytest.mark.parametrize('args, fragment', [
    (['--ros-args', '-p', 'gain:=2.0', '--param', 'use_sim_time:=true'], None),
    (['--ros-args', '-p', 'gian:=2.0'], "-p sets ['gian'], which node /g1/plant does not have"),
    (['--ros-args', '--param', 'gian:=2.0'], "-p sets ['gian']"),
    # A rule for a named node may be for another one; rcl applies it or not.
    (['--ros-args', '-p', 'other:gian:=2.0'], None),
    # After the ROS arguments end, -p belongs to the program.
    (['--ros-args', '-r', '__ns:=/g1', '--', '-p', 'gian:=2.0'], None),
], ids=['declared', 'misspelt', 'long form', 'other node', 'program argument'])
def test_parameter_overrides_the_node_does_not_have_are_named(args, fragment):
    from ehas_graph.node_arguments import undeclared_parameters_error
    node = _DeclaredNode('/g1/plant', ['gain', 'use_sim_time'])
    message = undeclared_parameters_error(node, ['plant_node', *args])
    if fragment is None:
        assert message is None
    else:
        assert fragment in message and "its parameters: ['gain', 'use_sim_time']" in message

_IDLE_NODE_PROBE = '''
import sys
from ehas_graph.runtime import run_node
import rclpy.node

def make_node():
    print('started', flush=True)
    return rclpy.node.Node('idle_probe')   # no timer, no traffic: nothing runs Python

sys.exit(run_node('probe', make_node, (), lambda node: print('shut down', flush=True)))
'''


def test_an_idle_node_stops_on_sigterm(ros_env):
    # The executor dispatches in slices in C++; the stop must be seen without any callback.
    probe = subprocess.Popen([sys.executable, '-c', _IDLE_NODE_PROBE], env=ros_env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert probe.stdout.readline().strip() == 'started'
        time.sleep(0.5)
        probe.send_signal(signal.SIGTERM)
        out, err = probe.communicate(timeout=30)
    finally:
        if probe.poll() is None:
            probe.kill()
            probe.wait()
    assert probe.returncode == 0, err
    assert out.count('shut down') == 1, out
