"""The launch files: what they start is what the packages install, and the launcher agrees.

The ``launch`` framework is not on PyPI, so where it is missing each launch file is imported with
``launch`` and ``launch_ros`` replaced by recording stand-ins and its ``Node`` actions are checked
against the console entry points of setup.py and the config files; where the framework is
importable the real one builds the description instead.
"""
import ast
import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

from ehas_bringup import launch_arguments, launcher
from ehas_bringup.errors import BringupError
from ehas_graph import parameter_files
from ehas_load_profile.scenario import SCENARIO_NAMES

PACKAGE = Path(__file__).resolve().parents[1]
SOURCE_SPACE = PACKAGE.parent
LAUNCH_FILES = sorted((PACKAGE / 'launch').glob('*.launch.py'))
#: File -> (time mode, namespaces, with the plant) it must start.
EXPECTED = {
    'sim_graph.launch.py': ('sim', [''], True),
    'realtime_graph.launch.py': ('realtime', [''], True),
    'driver_graph.launch.py': ('realtime', [''], False),
    'copies.launch.py': ('sim', ['copy1', 'copy2'], True),
}
#: Files that start the plant and the controller as one lockstep pair process.
COMPOSED = {'sim_composed.launch.py': ('sim', [''], True)}
HAVE_LAUNCH = importlib.util.find_spec('launch') is not None \
    and importlib.util.find_spec('launch_ros') is not None


class _Recorded:
    """Stand-in for a launch action or substitution: keeps what it was built with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context):
        return context.launch_configurations[self.args[0]]


def _stub_modules(log_dir):
    launch = types.ModuleType('launch')
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType('launch.actions')
    for name in ('DeclareLaunchArgument', 'OpaqueFunction', 'Shutdown'):
        setattr(actions, name, type(name, (_Recorded,), {}))
    logging = types.ModuleType('launch.logging')
    logging.launch_config = types.SimpleNamespace(log_dir=str(log_dir))
    substitutions = types.ModuleType('launch.substitutions')
    substitutions.LaunchConfiguration = _LaunchConfiguration
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')
    ros_actions.Node = type('Node', (_Recorded,), {})
    launch.actions, launch.logging, launch.substitutions = actions, logging, substitutions
    launch_ros.actions = ros_actions
    return {'launch': launch, 'launch.actions': actions, 'launch.logging': logging,
            'launch.substitutions': substitutions, 'launch_ros': launch_ros,
            'launch_ros.actions': ros_actions}


def _load(path):
    spec = importlib.util.spec_from_file_location(path.name.replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _stubbed_description(path, monkeypatch, log_dir):
    """The launch file's description built with the stand-ins (graph_launch imported anew)."""
    for name, module in _stub_modules(log_dir).items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.delitem(sys.modules, 'ehas_bringup.graph_launch', raising=False)
    return _load(path).generate_launch_description()


def _declared(description):
    """{name: (default, description)} of the DeclareLaunchArgument stand-ins, in order."""
    return {action.args[0]: (action.kwargs['default_value'], action.kwargs['description'])
            for action in description if type(action).__name__ == 'DeclareLaunchArgument'}


def _stubbed_nodes(path, monkeypatch, log_dir, **arguments):
    """Node stand-ins of a launch file, opaque functions run with the declared defaults
    (``arguments``: launch arguments given on the command line instead)."""
    description = _stubbed_description(path, monkeypatch, log_dir)
    defaults = {name: default for name, (default, _) in _declared(description).items()}
    assert set(arguments) <= set(defaults)
    context = types.SimpleNamespace(launch_configurations=dict(defaults, **arguments))
    nodes = []
    for action in description:
        kind = type(action).__name__
        if kind == 'OpaqueFunction':
            nodes += action.kwargs['function'](context, *action.kwargs.get('args', ()))
        elif kind == 'Node':
            nodes.append(action)
    return [node.kwargs for node in nodes]


def _file_parameters(path):
    """{name: value} a node takes from a generated parameter file."""
    document = parameter_files.load(Path(path).read_text())
    return parameter_files.parameters_for(document, '/any/node')


def console_scripts(package):
    tree = ast.parse((SOURCE_SPACE / package / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == 'entry_points':
            return {line.split('=')[0].strip()
                    for line in ast.literal_eval(node.value).get('console_scripts', [])}
    return set()


def test_every_launch_file_is_expected_and_installed():
    assert {path.name for path in LAUNCH_FILES} == set(EXPECTED) | set(COMPOSED)
    setup = (PACKAGE / 'setup.py').read_text()
    assert "('share/' + package_name + '/launch', glob('launch/*.launch.py'))" in setup


SEPARATE_FILES = [path for path in LAUNCH_FILES if path.name in EXPECTED]


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
@pytest.mark.parametrize('path', SEPARATE_FILES, ids=lambda path: path.name)
def test_launch_file_starts_installed_executables_with_their_config(path, monkeypatch, tmp_path):
    time_mode, namespaces, with_plant = EXPECTED[path.name]
    nodes = _stubbed_nodes(path, monkeypatch, tmp_path)
    expected = launcher.graph_nodes(with_plant)
    assert len(nodes) == len(expected) * len(namespaces)
    for index, node in enumerate(nodes):
        graph_node = expected[index % len(expected)]
        namespace = namespaces[index // len(expected)]
        assert (node['package'], node['executable']) == (graph_node.package,
                                                         graph_node.executable)
        assert node['executable'] in console_scripts(node['package']), node
        params_file, parameters = node['parameters']
        config = SOURCE_SPACE / node['package'] / 'config' / f'{graph_node.config}.yaml'
        assert Path(params_file).read_bytes() == config.read_bytes()
        # Without arguments the node's own file holds only what every graph node gets.
        assert Path(parameters).parent == tmp_path / 'parameters'
        assert _file_parameters(parameters) == launcher.node_parameters(graph_node, time_mode)
        assert node['namespace'] == namespace
        assert node['remappings'] == ([('/clock', f'/{namespace}/clock')] if namespace else [])
        assert 'prefix' not in node and 'ros_arguments' not in node   # any CPU, default level
        assert callable(node['on_exit'])


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
def test_composed_launch_file_starts_the_lockstep_pair_with_each_config(monkeypatch, tmp_path):
    nodes = _stubbed_nodes(PACKAGE / 'launch' / 'sim_composed.launch.py', monkeypatch, tmp_path)
    load_profile, pair = nodes
    graph_load_profile, = [node for node in launcher.GRAPH_NODES if not node.lockstep]
    assert load_profile['executable'] == graph_load_profile.executable
    assert _file_parameters(load_profile['parameters'][1]) == launcher.node_parameters(
        graph_load_profile, 'sim')
    package, executable, _ = launcher.LOCKSTEP_PAIR
    assert (pair['package'], pair['executable']) == (package, executable)
    assert executable in console_scripts(package)
    assert 'parameters' not in pair   # a process-wide file would apply to both nodes
    arguments = pair['arguments']
    for node in launcher.GRAPH_NODES:
        if node.lockstep:
            # Its config file first, then its own generated file, through its own option.
            options = [index for index, argument in enumerate(arguments)
                       if argument == node.pair_option]
            config, generated = (Path(arguments[index + 1]) for index in options)
            assert config.read_bytes() == (SOURCE_SPACE / node.package / 'config'
                                           / f'{node.config}.yaml').read_bytes()
            # The config file alone must put the node in sim mode with the right clock.
            document = yaml.safe_load(config.read_text())['/**']['ros__parameters']
            expected = launcher.node_parameters(node, 'sim')
            assert {name: document[name] for name in expected} == expected
            assert _file_parameters(generated) == expected


@pytest.mark.skipif(not HAVE_LAUNCH, reason='the launch framework is not importable here')
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda path: path.name)
def test_launch_file_loads_in_the_real_framework(path, monkeypatch, tmp_path):
    from launch import LaunchContext, LaunchDescription
    from launch.actions import OpaqueFunction
    from launch.logging import launch_config
    from launch_ros.actions import Node
    monkeypatch.setattr(launch_config, 'log_dir', str(tmp_path))
    description = _load(path).generate_launch_description()
    assert isinstance(description, LaunchDescription)
    context = LaunchContext()
    nodes = []
    for action in description.entities:   # in order: the arguments set their defaults first
        if isinstance(action, Node):
            nodes.append(action)
        elif isinstance(action, OpaqueFunction):
            nodes += [entity for entity in action.execute(context) or ()
                      if isinstance(entity, Node)]
        else:
            action.execute(context)
    if path.name in COMPOSED:
        assert [(node.node_package, node.node_executable) for node in nodes] == [
            ('ehas_load_profile', 'load_profile_node'), launcher.LOCKSTEP_PAIR[:2]]
        return
    time_mode, namespaces, with_plant = EXPECTED[path.name]
    assert len(nodes) == len(launcher.graph_nodes(with_plant)) * len(namespaces)
    for node in nodes:
        assert node.node_package in {n.package for n in launcher.graph_nodes(with_plant)}
        assert node.node_executable in console_scripts(node.node_package)


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
def test_composed_copies_run_one_lockstep_pair_per_copy(monkeypatch, tmp_path):
    nodes = _stubbed_nodes(PACKAGE / 'launch' / 'copies.launch.py', monkeypatch, tmp_path,
                           copies='3', composed='true')
    assert [(node['executable'], node['namespace']) for node in nodes] == [
        (executable, f'copy{k}') for k in (1, 2, 3)
        for executable in ('load_profile_node', launcher.LOCKSTEP_PAIR[1])]
    assert all(node['remappings'] == [('/clock', f"/{node['namespace']}/clock")]
               for node in nodes)


#: Arguments every launch file declares, and those only some do.
COMMON_ARGUMENTS = ('namespace', 'params_file', 'error_gain', 'error_rate_gain', 'output_gain',
                    'scenario', 'log_level')


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda path: path.name)
def test_every_launch_file_declares_its_arguments_with_descriptions(path, monkeypatch, tmp_path):
    declared = _declared(_stubbed_description(path, monkeypatch, tmp_path))
    expected = set(COMMON_ARGUMENTS)
    if path.name != 'driver_graph.launch.py':
        expected.add('leakage_opening')
    if path.name == 'copies.launch.py':
        expected |= {'copies', 'time_mode', 'composed'}
    assert set(declared) == expected
    for name, (default, description) in declared.items():
        assert len(description) > 20 and '\n' not in description, name
        assert default == {'copies': '2', 'time_mode': 'sim', 'composed': 'false'}.get(name, '')


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
def test_launch_arguments_reach_each_node_after_its_config(monkeypatch, tmp_path):
    gains = tmp_path / 'best_gains.yaml'
    # As the main job writes best_gains.yaml (ehas_pso_tuner.outputs).
    gains.write_text(parameter_files.dump('/**', dict(error_gain=3000.0, error_rate_gain=12.5,
                                                      output_gain=0.8)))
    duty_cycle = tmp_path / 'cycle.csv'
    duty_cycle.write_text('time,load\n0,0\n1,100\n')
    nodes = _stubbed_nodes(PACKAGE / 'launch' / 'sim_graph.launch.py', monkeypatch,
                           tmp_path / 'log', namespace='/rig1/', params_file=str(gains),
                           error_gain='4898.6', leakage_opening='235e-5', scenario=str(duty_cycle),
                           log_level='WARN')
    files = {node['executable']: _file_parameters(node['parameters'][1]) for node in nodes}
    # The command line's KI wins over the file's; KP and KU come from the file.
    assert files['fuzzy_controller_node'] == dict(time_mode='sim', use_sim_time=True,
                                                  error_gain=4898.6, error_rate_gain=12.5,
                                                  output_gain=0.8)
    assert files['plant_node'] == dict(time_mode='sim', use_sim_time=False,
                                       leakage_opening=235e-5)
    assert files['load_profile_node'] == dict(time_mode='sim', use_sim_time=True,
                                              scenario=str(duty_cycle))
    for node in nodes:
        assert node['namespace'] == 'rig1'
        assert node['remappings'] == [('/clock', '/rig1/clock')]
        assert node['ros_arguments'] == ['--log-level', 'warn']
        assert Path(node['parameters'][1]).name.startswith('rig1.')


def _plan(tmp_path, text=None, **values):
    """graph_plan of sim_graph's arguments (``text``: the params_file's content)."""
    arguments = {argument.name: argument.default
                 for argument in launch_arguments.declared_arguments()}
    if text is not None:
        (tmp_path / 'params.yaml').write_text(text)
        arguments['params_file'] = str(tmp_path / 'params.yaml')
    return launch_arguments.graph_plan(dict(arguments, **values))


def _by_node(plan):
    return {(namespace, node.name): values for (namespace, node), values in plan.parameters.items()}


def test_params_file_names_go_to_the_nodes_that_declare_them(tmp_path):
    text = ('/**:\n  ros__parameters:\n    control_rate: 500.0\n    control_period: 2e-3\n'
            '    error_gain: 2500.0\n    time_mode: sim\n'
            'plant:\n  ros__parameters:\n    mass: 20.0\n')
    parameters = _by_node(_plan(tmp_path, text))
    assert parameters['', 'fuzzy_controller'] == dict(time_mode='sim', use_sim_time=True,
                                                      control_rate=500.0, error_gain=2500.0)
    assert parameters['', 'load_profile'] == dict(time_mode='sim', use_sim_time=True,
                                                  control_rate=500.0)
    # 2e-3 is a double for rcl (PyYAML would read a string), and /plant's own section applies.
    assert parameters['', 'plant'] == dict(time_mode='sim', use_sim_time=False,
                                           control_period=2e-3, mass=20.0)


def test_params_file_sections_apply_per_copy_as_rcl_applies_them(tmp_path):
    text = ('/**:\n  ros__parameters:\n    output_gain: 0.7\n'
            '/lab/copy2/fuzzy_controller:\n  ros__parameters:\n    output_gain: 0.9\n')
    arguments = {argument.name: argument.default
                 for argument in launch_arguments.declared_arguments(copies=True)}
    (tmp_path / 'params.yaml').write_text(text)
    plan = launch_arguments.graph_plan(dict(arguments, namespace='lab', copies='2',
                                            params_file=str(tmp_path / 'params.yaml')))
    assert plan.namespaces == ('lab/copy1', 'lab/copy2')
    parameters = _by_node(plan)
    assert parameters['lab/copy1', 'fuzzy_controller']['output_gain'] == 0.7
    assert parameters['lab/copy2', 'fuzzy_controller']['output_gain'] == 0.9
    assert 'output_gain' not in parameters['lab/copy2', 'plant']


@pytest.mark.parametrize('text, fragment', [
    ('/**:\n  ros__parameters:\n    error_gian: 1.0\n',
     "sets ['error_gian'], which no node it applies to declares; the nodes' parameters: "
     "fuzzy_controller: ['arming_ramp_rate'"),
    # The plant does not declare the controller's gains: a section for it alone is refused.
    ('/plant:\n  ros__parameters:\n    error_gain: 1.0\n', "sets ['error_gain'], which no node"),
    ('/g1/plant:\n  ros__parameters:\n    mass: 20.0\n',
     "has a section '/g1/plant' that applies to no node of the graph ['/fuzzy_controller', "
     "'/load_profile', '/plant']"),
    ('/**:\n  ros__parameters:\n    time_mode: realtime\n',
     "sets time_mode to 'realtime' for /fuzzy_controller, which the sim graph runs with 'sim'"),
    ('/**:\n  ros__parameters:\n    use_sim_time: true\n',
     'sets use_sim_time to True for /plant, which the sim graph runs with False'),
    ('/**:\n  ros__parameters: 5\n', "has a section '/**' whose ros__parameters is not a mapping"),
    ('plant: [1, 2]\n', 'has no ros__parameters section'),
    ('[1, 2]\n', 'holds a list: use a YAML file'),
    ('/**: {ros__parameters: {a: [}\n', 'is not valid YAML'),
])
def test_a_params_file_that_does_not_fit_the_graph_is_refused_in_one_line(tmp_path, text,
                                                                          fragment):
    with pytest.raises(BringupError) as refusal:
        _plan(tmp_path, text)
    message = str(refusal.value)
    assert message.startswith(f"params_file:={tmp_path / 'params.yaml'} ")
    assert fragment in message and '\n' not in message, message


@pytest.mark.parametrize('values, fragment', [
    ({'error_gain': 'abc'}, "error_gain:=abc is not allowed: use a finite number (1/m)"),
    ({'leakage_opening': 'inf'}, 'leakage_opening:=inf is not allowed: use a finite number (m)'),
    ({'scenario': 'digger'}, f'scenario:=digger is not allowed: use one of '
                             f'{list(SCENARIO_NAMES)} or the path of an existing .csv/.yaml/.yml '
                             'duty cycle'),
    ({'log_level': 'loud'}, "log_level:=loud is not allowed: use one of ['debug', 'info'"),
    ({'namespace': '1rig'}, 'namespace:=1rig is not allowed'),
    ({'params_file': '/no/such.yaml'}, "params_file:=/no/such.yaml does not exist: use a YAML"),
    ({'time_mode': 'fast'}, "time_mode='fast' is not allowed"),
    ({'copies': '0'}, 'copies:=0 is not allowed: use a whole number >= 1'),
    ({'composed': 'yes'}, "composed:=yes is not allowed: use 'true' or 'false'"),
    ({'composed': 'true', 'time_mode': 'realtime'}, 'composed lockstep pair needs time_mode sim'),
])
def test_a_bad_argument_is_refused_in_one_line(tmp_path, values, fragment):
    with pytest.raises(BringupError) as refusal:
        _plan(tmp_path, **values)
    assert fragment in str(refusal.value) and '\n' not in str(refusal.value), str(refusal.value)


def test_the_driver_graph_needs_realtime_mode_and_has_no_plant_arguments(tmp_path):
    with pytest.raises(BringupError, match='needs time_mode realtime'):
        launch_arguments.graph_plan({}, 'sim', with_plant=False)
    names = {argument.name for argument in launch_arguments.declared_arguments(with_plant=False)}
    assert 'leakage_opening' not in names
    plan = launch_arguments.graph_plan({'error_gain': '3000'}, 'realtime', with_plant=False)
    assert {node.name for _, node in plan.parameters} == {'fuzzy_controller', 'load_profile'}


def test_every_graph_node_declares_rclpy_s_and_its_config_file_s_parameters():
    for node in launcher.GRAPH_NODES:
        names = launch_arguments.declared_parameters(node)
        assert {'time_mode', 'use_sim_time', 'start_type_description_service'} <= names
        assert {'error_gain', 'leakage_opening', 'scenario'} & names == {
            'fuzzy_controller': {'error_gain'}, 'plant': {'leakage_opening'},
            'load_profile': {'scenario'}}[node.name]


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
def test_a_graph_node_that_ends_while_the_launch_runs_ends_the_launch(monkeypatch, tmp_path):
    _stubbed_description(PACKAGE / 'launch' / 'sim_graph.launch.py', monkeypatch, tmp_path)
    from ehas_bringup import graph_launch
    exited = graph_launch._graph_node_exited

    def event(returncode):
        return types.SimpleNamespace(returncode=returncode,
                                     action=types.SimpleNamespace(name='plant_node-3'))

    running = types.SimpleNamespace(is_shutdown=False)
    with pytest.raises(BringupError, match='^plant_node-3 exited with code 1: the graph is '
                                           'stopped'):
        exited(event(1), running)
    shutdown, = exited(event(0), running)
    assert shutdown.kwargs == {'reason': 'plant_node-3 ended: the graph is stopped'}
    # During the launch's own shutdown (SIGINT) every exit is expected.
    assert exited(event(-2), types.SimpleNamespace(is_shutdown=True)) is None
