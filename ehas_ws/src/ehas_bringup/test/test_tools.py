"""The ``param`` and ``topic_echo`` tools against a small node started in a subprocess.

The node declares parameters the way the project's nodes do (descriptor with range, read-only,
an on-set callback refusing some values) and publishes a String and a JointState, so the tools'
parsing, printing and exit codes are checked end to end over real services and topics.
"""
import io
import math
import subprocess
import sys
import textwrap

import pytest
import yaml

from ehas_bringup import launcher
from ehas_bringup import param
from ehas_log import topic_echo

NAMESPACE = 'tools_test'
NODE = f'/{NAMESPACE}/knob'

KNOB_NODE = textwrap.dedent('''
    import signal

    import rclpy
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String


    class Knob(Node):
        def __init__(self):
            super().__init__('knob')
            self.declare_parameter('gain', 2.5, ParameterDescriptor(
                description='a gain, 1', floating_point_range=[
                    FloatingPointRange(from_value=0.0, to_value=100.0, step=0.0)]))
            self.declare_parameter('label', 'fixed', ParameterDescriptor(
                description='read-only label', read_only=True))
            self.declare_parameter('count', 3)
            self.declare_parameter('weights', [1.0, 2.0])
            self.add_on_set_parameters_callback(self.check)
            self.state = self.create_publisher(JointState, 'state', 10)
            self.text = self.create_publisher(String, 'chatter', 10)
            self.k = 0
            self.create_timer(0.02, self.tick)

        def check(self, params):
            for p in params:
                if p.name == 'gain' and p.value == 13.0:
                    return SetParametersResult(successful=False, reason='gain=13.0 is unlucky')
            return SetParametersResult(successful=True)

        def tick(self):
            self.k += 1
            msg = JointState(name=['piston'], position=[0.001 * self.k], velocity=[0.5])
            msg.header.stamp.sec = self.k
            self.state.publish(msg)
            self.text.publish(String(data=f'hello {self.k}'))


    # SIGINT only sets a flag the loop checks: rclpy's handler shut the context down under a
    # timer callback that was publishing ("publisher's context is invalid", exit code 1 at a
    # loaded test's teardown).
    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))
    node = Knob()
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
''')


@pytest.fixture(scope='module')
def knob(ros_env, tmp_path_factory):
    """The knob node running in namespace /tools_test for the whole module."""
    folder = tmp_path_factory.mktemp('knob')
    script = folder / 'knob_node.py'
    script.write_text(KNOB_NODE)
    proc = launcher.start_process([sys.executable, str(script), '--ros-args', '-r',
                                  f'__ns:=/{NAMESPACE}'], folder / 'knob.log', env=ros_env,
                                 description='knob test node')
    yield proc
    assert proc.stop(timeout=5.0) == 0, proc.read_log()


def tool(ros_env, module, *args, timeout=30.0):
    """Run a tool as its users do (a separate process); return (exit code, stdout, stderr)."""
    done = subprocess.run([sys.executable, '-m', module, *args], env=ros_env,
                          capture_output=True, text=True, timeout=timeout)
    return done.returncode, done.stdout, done.stderr


def run_param(ros_env, *args):
    return tool(ros_env, 'ehas_bringup.param', *args)


def param_in_process(ros_node, *argv):
    """Run one ``param`` command through the in-process node (no process start-up per call)."""
    out, err = io.StringIO(), io.StringIO()
    code = param.execute(ros_node, param.build_parser().parse_args(['--timeout', '10', *argv]),
                         out, err)
    return code, out.getvalue(), err.getvalue()


def test_command_line_get_and_set(knob, ros_env):
    code, out, err = run_param(ros_env, '--timeout', '15', 'get', NODE, 'gain')
    assert (code, out.strip()) == (0, 'Double value is: 2.5'), err
    code, out, err = run_param(ros_env, 'set', NODE, 'gain', '42.5')
    assert (code, out.strip()) == (0, 'Set parameter successful'), err
    code, out, err = run_param(ros_env, 'set', NODE, 'gain', '13.0')
    assert code == 1 and err.strip() == 'Setting parameter failed: gain=13.0 is unlucky'
    assert run_param(ros_env, 'get', NODE, 'gain', '--hide-type')[1].strip() == '42.5'


def test_set_refusals_change_nothing(knob, ros_node):
    assert param_in_process(ros_node, 'set', NODE, 'gain', '7.5')[0] == 0
    # YAML typing like ros2 param set: 42 is an integer, and a double parameter refuses it.
    code, _, err = param_in_process(ros_node, 'set', NODE, 'gain', '42')
    assert code == 1 and 'Setting parameter failed' in err
    code, _, err = param_in_process(ros_node, 'set', NODE, 'gain', '150.0')
    assert code == 1 and 'Setting parameter failed' in err and 'out of range' in err
    code, _, err = param_in_process(ros_node, 'set', NODE, 'gain', '.nan')
    # rclpy's range check refuses NaN before the node's callback runs.
    assert code == 1 and 'Setting parameter failed' in err and 'nan' in err
    code, _, err = param_in_process(ros_node, 'set', NODE, 'label', 'other')
    assert code == 1 and 'read-only' in err
    assert param_in_process(ros_node, 'get', NODE, 'gain')[1].strip() == 'Double value is: 7.5'
    assert param_in_process(ros_node, 'get', NODE, 'label')[1].strip() == \
        'String value is: fixed'


def test_get_list_describe_dump(knob, ros_node):
    assert param_in_process(ros_node, 'set', NODE, 'weights', '[0.5, 1.5, 2.5]')[0] == 0
    assert param_in_process(ros_node, 'get', NODE, 'weights')[1].strip() == \
        'Double array value is: [0.5, 1.5, 2.5]'
    assert param_in_process(ros_node, 'get', NODE, 'count')[1].strip() == 'Integer value is: 3'
    code, out, _ = param_in_process(ros_node, 'get', NODE, 'missing')
    assert (code, out.strip()) == (1, 'Parameter not set.')

    code, out, _ = param_in_process(ros_node, 'list', NODE, '--param-type')
    lines = out.splitlines()
    assert '  gain (type: double)' in lines and '  label (type: string)' in lines
    assert '  use_sim_time (type: boolean)' in lines
    code, out, _ = param_in_process(ros_node, 'list', NODE, '--filter', '^g')
    assert out.splitlines() == ['  gain']

    code, out, err = param_in_process(ros_node, 'describe', NODE, 'gain', 'label', 'missing')
    assert code == 1 and err.strip() == 'Parameter not set: missing'
    assert 'Parameter name: gain\n  Type: double\n  Description: a gain, 1\n  Constraints:\n' \
           '    Min value: 0.0\n    Max value: 100.0\n    Step: 0.0' in out
    assert 'Parameter name: label' in out and 'Read only: true' in out

    code, out, _ = param_in_process(ros_node, 'dump', NODE)
    dumped = yaml.safe_load(out)[NODE]['ros__parameters']
    assert dumped['weights'] == [0.5, 1.5, 2.5] and dumped['count'] == 3
    assert dumped['label'] == 'fixed'


def test_unreachable_node_names_node_and_domain(ros_env):
    code, out, err = run_param(ros_env, '--timeout', '0.5', 'get', '/nobody/here', 'x')
    assert code == param.EXIT_UNREACHABLE
    assert '/nobody/here' in err and f'ROS_DOMAIN_ID={ros_env["ROS_DOMAIN_ID"]}' in err


@pytest.mark.parametrize('text, type_code, value', [
    ('1', 2, 1), ('1.0', 3, 1.0), ('true', 1, True), ('abc', 4, 'abc'), ('.inf', 3, math.inf),
    ('[1, 2]', 7, [1, 2]), ('[1.0, 2.5]', 8, [1.0, 2.5]), ('[a, b]', 9, ['a', 'b']),
])
def test_set_values_are_typed_like_ros2_param(text, type_code, value):
    parsed = param.parse_value(text)
    assert parsed.type == type_code and param.python_value(parsed) == value


def test_mixed_array_stays_string_and_bad_input_is_usage_error():
    assert param.python_value(param.parse_value('[1, a]')) == '[1, a]'
    with pytest.raises(param.ParamToolError, match='not valid YAML') as info:
        param.parse_value('a: b: c')
    assert info.value.exit_code == param.EXIT_USAGE
    assert param.resolve_node_name('copy1/plant') == '/copy1/plant'
    with pytest.raises(param.ParamToolError, match='not valid'):
        param.resolve_node_name('1bad')


def test_echo_discovers_type_and_prints_yaml(knob, ros_env):
    code, out, err = tool(ros_env, 'ehas_log.topic_echo', f'/{NAMESPACE}/state',
                          '--count', '2', '--timeout', '15')
    assert code == 0, err
    blocks = [b for b in out.split('---\n') if b.strip()]
    assert len(blocks) == 2
    first = yaml.safe_load(blocks[0])
    assert first['name'] == ['piston'] and first['velocity'] == [0.5]
    assert first['header']['frame_id'] == '' and first['effort'] == []


def test_echo_csv_with_explicit_type(knob, ros_env):
    code, out, err = tool(ros_env, 'ehas_log.topic_echo', f'{NAMESPACE}/state',
                          '--type', 'sensor_msgs/JointState', '--count', '3', '--csv',
                          'header.stamp.sec,position[0],name')
    assert code == 0, err
    header, *rows = out.splitlines()
    assert header == 'header.stamp.sec,position[0],name' and len(rows) == 3
    secs = [int(row.split(',')[0]) for row in rows]
    assert secs == sorted(set(secs))
    assert all(float(row.split(',')[1]) == pytest.approx(0.001 * int(row.split(',')[0]))
               for row in rows)


def test_echo_errors(knob, ros_env):
    # 6 s: a new process on a loaded machine took more than 2 s to discover the chatter publisher.
    code, _, err = tool(ros_env, 'ehas_log.topic_echo', '/no/such/topic',
                        '--timeout', '6')
    assert code == topic_echo.EXIT_NOT_FOUND and '/no/such/topic' in err
    # The topics that do exist are listed, so a typo is found at once.
    assert 'Topics with publishers: ' in err and f'/{NAMESPACE}/chatter' in err, err
    code, _, err = tool(ros_env, 'ehas_log.topic_echo', '/no/such/topic',
                        '--type', 'std_msgs/msg/String', '--max-wait', '0.5')
    assert code == topic_echo.EXIT_NOT_FOUND and 'no message on /no/such/topic' in err
    with pytest.raises(topic_echo.TopicEchoError, match='not installed'):
        topic_echo.import_message_type('no_such_pkg/msg/Thing')
    with pytest.raises(topic_echo.TopicEchoError, match='field path'):
        topic_echo.parse_fields('position[x]')


def test_options_after_the_verb_and_load_of_a_parameter_file(knob, ros_node, tmp_path):
    args = param.build_parser().parse_args(['dump', NODE, '--timeout', '20'])
    assert (args.verb, args.timeout) == ('dump', 20.0)
    assert param.build_parser().parse_args(['--timeout', '3', 'get', NODE, 'gain']).timeout == 3.0
    good = tmp_path / 'good.yaml'
    # The wildcard entry and the node's own (which wins), as rcl applies a --params-file.
    good.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'gain': 1.0, 'count': 9}},
                                    NODE: {'ros__parameters': {'gain': 4.5}},
                                    '/other': {'ros__parameters': {'gain': 99.0}}}))
    code, out, err = param_in_process(ros_node, 'load', NODE, str(good))
    assert code == 0, err
    assert sorted(out.splitlines()) == ['Set parameter count successful',
                                        'Set parameter gain successful']
    assert param_in_process(ros_node, 'get', NODE, 'gain')[1].strip() == 'Double value is: 4.5'
    refused = tmp_path / 'refused.yaml'
    refused.write_text(yaml.safe_dump({NODE.lstrip('/'): {'ros__parameters': {
        'gain': 13.0, 'count': 4}}}))
    code, out, err = param_in_process(ros_node, 'load', NODE, str(refused))
    assert code == 1 and err.strip() == 'Set parameter gain failed: gain=13.0 is unlucky'
    assert out.strip() == 'Set parameter count successful'
    for text, message in (('/nobody: {ros__parameters: {gain: 1.0}}', 'no entry for'),
                          ('/**: [1, 2]', 'has no ros__parameters mapping'),
                          ('{[', 'cannot be read as a parameter file')):
        refused.write_text(text)
        code, _, err = param_in_process(ros_node, 'load', NODE, str(refused))
        assert code == param.EXIT_USAGE and message in err, err
