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

from ehas_bringup import launcher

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


def _stub_modules():
    launch = types.ModuleType('launch')
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType('launch.actions')
    actions.DeclareLaunchArgument = type('DeclareLaunchArgument', (_Recorded,), {})
    actions.OpaqueFunction = type('OpaqueFunction', (_Recorded,), {})
    substitutions = types.ModuleType('launch.substitutions')
    substitutions.LaunchConfiguration = _LaunchConfiguration
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')
    ros_actions.Node = type('Node', (_Recorded,), {})
    launch.actions, launch.substitutions, launch_ros.actions = actions, substitutions, ros_actions
    return {'launch': launch, 'launch.actions': actions, 'launch.substitutions': substitutions,
            'launch_ros': launch_ros, 'launch_ros.actions': ros_actions}


def _load(path):
    spec = importlib.util.spec_from_file_location(path.name.replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _stubbed_nodes(path, monkeypatch, **arguments):
    """Node stand-ins of a launch file, opaque functions run with the declared defaults
    (``arguments``: launch arguments given on the command line instead)."""
    for name, module in _stub_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    description = _load(path).generate_launch_description()
    defaults = {action.args[0] if action.args else action.kwargs['name']:
                action.kwargs['default_value'] for action in description
                if type(action).__name__ == 'DeclareLaunchArgument'}
    assert set(arguments) <= set(defaults)
    context = types.SimpleNamespace(launch_configurations=dict(defaults, **arguments))
    nodes = []
    for action in description:
        kind = type(action).__name__
        if kind == 'OpaqueFunction':
            nodes += action.kwargs['function'](context)
        elif kind == 'Node':
            nodes.append(action)
    return [node.kwargs for node in nodes]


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
def test_launch_file_starts_installed_executables_with_their_config(path, monkeypatch):
    time_mode, namespaces, with_plant = EXPECTED[path.name]
    nodes = _stubbed_nodes(path, monkeypatch)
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
        assert parameters == launcher.node_parameters(graph_node, time_mode)
        assert node['namespace'] == namespace
        assert node['remappings'] == ([('/clock', f'/{namespace}/clock')] if namespace else [])
        assert 'prefix' not in node   # any CPU, as start_graph's default


@pytest.mark.skipif(HAVE_LAUNCH, reason='the launch framework is importable: tested for real')
def test_composed_launch_file_starts_the_lockstep_pair_with_each_config(monkeypatch):
    nodes = _stubbed_nodes(PACKAGE / 'launch' / 'sim_composed.launch.py', monkeypatch)
    load_profile, pair = nodes
    graph_load_profile, = [node for node in launcher.GRAPH_NODES if not node.lockstep]
    assert load_profile['executable'] == graph_load_profile.executable
    assert load_profile['parameters'][1] == launcher.node_parameters(graph_load_profile, 'sim')
    package, executable, _ = launcher.LOCKSTEP_PAIR
    assert (pair['package'], pair['executable']) == (package, executable)
    assert executable in console_scripts(package)
    assert 'parameters' not in pair   # a process-wide file would apply to both nodes
    arguments = pair['arguments']
    for node in launcher.GRAPH_NODES:
        if node.lockstep:
            path = Path(arguments[arguments.index(node.pair_option) + 1])
            assert path.read_bytes() == (SOURCE_SPACE / node.package / 'config'
                                         / f'{node.config}.yaml').read_bytes()
            # The config file alone must put the node in sim mode with the right clock.
            document = yaml.safe_load(path.read_text())['/**']['ros__parameters']
            expected = launcher.node_parameters(node, 'sim')
            assert {name: document[name] for name in expected} == expected


@pytest.mark.skipif(not HAVE_LAUNCH, reason='the launch framework is not importable here')
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda path: path.name)
def test_launch_file_loads_in_the_real_framework(path):
    from launch import LaunchContext, LaunchDescription
    from launch.actions import OpaqueFunction
    from launch_ros.actions import Node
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
def test_composed_copies_run_one_lockstep_pair_per_copy(monkeypatch):
    nodes = _stubbed_nodes(PACKAGE / 'launch' / 'copies.launch.py', monkeypatch, copies='3',
                           composed='true')
    assert [(node['executable'], node['namespace']) for node in nodes] == [
        (executable, f'copy{k}') for k in (1, 2, 3)
        for executable in ('load_profile_node', launcher.LOCKSTEP_PAIR[1])]
    assert all(node['remappings'] == [('/clock', f"/{node['namespace']}/clock")]
               for node in nodes)


def test_the_driver_graph_needs_realtime_mode():
    with pytest.raises(Exception, match='needs time_mode realtime'):
        launcher.launch_nodes(dict, 'sim', with_plant=False)
    with pytest.raises(Exception, match="time_mode='fast' is not allowed"):
        launcher.launch_nodes(dict, 'fast')


def test_the_composed_pair_needs_sim_mode():
    with pytest.raises(Exception, match='composed lockstep pair needs time_mode sim'):
        launcher.launch_nodes(dict, 'realtime', composed=True)
