"""The launch files' arguments and what a launch starts, without the launch framework.

Each file in ``launch/`` declares :func:`declared_arguments` (through
:mod:`ehas_bringup.graph_launch`); when it runs, :func:`graph_plan` checks the values given
(``name:=value``) and works out every node's parameters, :meth:`GraphPlan.write_files` writes
them as one parameter file per node (loaded after the node's config file) and
:meth:`GraphPlan.node_actions` makes the launch_ros ``Node`` actions from
:data:`ehas_bringup.launcher.GRAPH_NODES`. A value that cannot be used raises
:class:`~ehas_bringup.errors.BringupError` with one line naming the argument, before any node
starts.

Precedence, as rcl applies several files: the node's config file, then ``params_file``, then the
arguments that set one parameter (``error_gain:=...``). ``params_file`` is split per node: each
name goes to the nodes that declare it, section by section as rcl applies sections (``/**``,
``/plant``, ``/copy1/*``). The nodes refuse a ``--params-file`` that sets a name they do not
declare (a misspelt name in a rig file must not pass silently, :mod:`ehas_graph.node_arguments`),
so ``best_gains.yaml`` given whole to the plant would stop it; here a name that no node the
section applies to declares is refused instead, with the nodes' parameters. What a node declares
is its config file's names and :data:`RCLPY_PARAMETERS` (``test_node_help.py`` compares every
node's declared parameters with its config file).
"""
import dataclasses
import math
import os
import re
from pathlib import Path

from ehas_bringup.errors import BringupError
from ehas_bringup.launcher import GRAPH_NODES, LOCKSTEP_PAIR, check_time_mode, config_file, \
    graph_nodes, lockstep_pair_arguments, node_parameters, write_params_file
from ehas_graph import contract, parameter_files
from ehas_graph.contract import clock_remappings
from ehas_graph.node_arguments import PARAMS_FILE_FORM, params_file_error
from ehas_graph.ros_domain import realtime_transport
from ehas_load_profile.scenario import FILE_EXTENSIONS, SCENARIO_NAMES

#: Parameters that rclpy declares on every node, beside those of the node's config file.
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')
#: rcutils' severities, the values of ``--ros-args --log-level``.
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')
#: A relative ROS namespace: names of letters, digits and underscores, none starting with a digit.
_NAMESPACE = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*')
_CONFIG_VALUE = "'' = the value of the node's config file"


@dataclasses.dataclass(frozen=True)
class LaunchArgument:
    """A launch argument as ``ros2 launch ... --show-args`` lists it."""

    name: str
    description: str
    default: str = ''


#: Launch arguments that set one number parameter of the same name: -> (graph node, what, unit).
NUMBER_ARGUMENTS = {
    'error_gain': (contract.CONTROLLER, 'KI of the fuzzy PI controller', '1/m'),
    'error_rate_gain': (contract.CONTROLLER, 'KP of the fuzzy PI controller', 's/m'),
    'output_gain': (contract.CONTROLLER, 'KU of the fuzzy PI controller', 'V'),
    'leakage_opening': (contract.PLANT, "X0, the plant's equivalent null leakage opening", 'm'),
}


def declared_arguments(with_plant=True, copies=False):
    """The launch arguments of a launch file, in the order ``--show-args`` lists them.

    Parameters
    ----------
    with_plant : bool
        False: the driver graph (no plant, so no ``leakage_opening``).
    copies : bool
        True: ``copies.launch.py``, which also takes ``copies``, ``time_mode`` and ``composed``
        and whose ``namespace`` is the parent of the copies.

    Returns
    -------
    tuple of LaunchArgument
    """
    arguments = []
    if copies:
        arguments += [
            LaunchArgument('copies', 'number of graph copies, copy1 ... copyN (a whole number '
                           '>= 1)', '2'),
            LaunchArgument('time_mode', "'sim' (the plant's lockstep clock) or 'realtime' (the "
                           'wall clock)', 'sim'),
            LaunchArgument('composed', "'true': the plant and the controller of each copy in "
                           'one lockstep_pair process (sim mode only)', 'false')]
        namespace = "parent namespace of the copies ('' = the root: /copy1 ... /copyN)"
    else:
        namespace = "namespace of the graph ('' = the root); its clock is /<namespace>/clock"
    arguments += [
        LaunchArgument('namespace', namespace),
        LaunchArgument('params_file', 'ROS parameter file for the graph (e.g. '
                       'out/demo-*/best_gains.yaml): each name goes to the nodes that declare '
                       "it, a name that no node declares is refused; '' = none")]
    arguments += [LaunchArgument(name, f'{what} ({unit}); {_CONFIG_VALUE}')
                  for name, (node, what, unit) in NUMBER_ARGUMENTS.items()
                  if with_plant or node != contract.PLANT]
    arguments += [
        LaunchArgument('scenario', "scenario of the load profile: 'excavator' or the path of a "
                       f"{'/'.join(FILE_EXTENSIONS)} duty cycle (docs/scenario.md); "
                       f'{_CONFIG_VALUE}'),
        LaunchArgument('log_level', f"log level of every node: {', '.join(LOG_LEVELS)}; '' = "
                       'info')]
    return tuple(arguments)


def declared_parameters(node):
    """Names that a :class:`~ehas_bringup.launcher.GraphNode` declares: those of its config
    file, the launcher's (:func:`~ehas_bringup.launcher.node_parameters`) and rclpy's."""
    with open(config_file(node.package, node.config), encoding='utf-8') as stream:
        document = parameter_files.load(stream)
    names = parameter_files.parameters_for(document, '/' + node.name) or {}
    return frozenset(names) | set(node_parameters(node, contract.TIME_MODES[0])) \
        | set(RCLPY_PARAMETERS)


def full_name(namespace, node):
    """Fully qualified name of ``node`` (a GraphNode) in ``namespace`` (relative, '' = root)."""
    return f'/{namespace}/{node.name}' if namespace else f'/{node.name}'


@dataclasses.dataclass(frozen=True)
class GraphPlan:
    """What a launch starts, checked (:func:`graph_plan`)."""

    time_mode: str
    with_plant: bool
    #: The plant and the controller of each copy in one :data:`LOCKSTEP_PAIR` process.
    composed: bool
    #: Namespaces of the graph copies, relative ('' = the root).
    namespaces: tuple
    #: (namespace, GraphNode) -> the parameters it gets after its config file.
    parameters: dict
    #: ``--log-level`` of every node ('' = the nodes' default).
    log_level: str

    def write_files(self, directory):
        """Write each node's :attr:`parameters` to ``directory/[<namespace>.]<config>.yaml``.

        Returns
        -------
        dict
            (namespace, GraphNode) -> Path of its file.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        return {(namespace, node): write_params_file(
                    directory / '.'.join([*filter(None, namespace.split('/')), node.config,
                                          'yaml']), parameters)
                for (namespace, node), parameters in self.parameters.items()}

    def node_actions(self, node_action, files, **options):
        """launch_ros ``Node`` actions of every copy, in :data:`GRAPH_NODES` order.

        Parameters
        ----------
        node_action : type
            ``launch_ros.actions.Node`` (passed in so that this module needs no launch framework).
        files : dict
            (namespace, GraphNode) -> its parameter file (:meth:`write_files`).
        **options
            Further keyword arguments of every action (e.g. ``on_exit``).

        Returns
        -------
        list
        """
        if self.log_level:
            options['ros_arguments'] = ['--log-level', self.log_level]
        if self.time_mode == 'realtime':
            # The launch's own environment is what the nodes inherit.
            options['additional_env'] = realtime_transport(os.environ)
        actions = []
        for namespace in self.namespaces:
            common = dict(namespace=namespace, remappings=clock_remappings(namespace),
                          output='screen', emulate_tty=True, **options)
            for node in graph_nodes(self.with_plant):
                if not (self.composed and node.lockstep):
                    actions.append(node_action(
                        package=node.package, executable=node.executable,
                        parameters=[str(config_file(node.package, node.config)),
                                    str(files[namespace, node])], **common))
            if self.composed:
                package, executable, _ = LOCKSTEP_PAIR
                # Each node of the pair takes its files through its own option: a process-wide
                # file would apply to both.
                actions.append(node_action(
                    package=package, executable=executable, arguments=lockstep_pair_arguments(
                        {node: [config_file(node.package, node.config), files[namespace, node]]
                         for node in GRAPH_NODES if node.lockstep}), **common))
        return actions


def graph_plan(values, time_mode='sim', with_plant=True, composed=False):
    """Check the launch arguments and work out every node's parameters.

    Parameters
    ----------
    values : mapping
        Launch argument -> its text (the launch configurations of :func:`declared_arguments`);
        ``copies``, ``time_mode`` and ``composed``, where given, override the next three.
    time_mode : str
        ``'sim'`` or ``'realtime'``.
    with_plant : bool
        False: a driver takes the plant's place (realtime mode only).
    composed : bool
        The plant and the controller in one process (sim mode only).

    Returns
    -------
    GraphPlan

    Raises
    ------
    BringupError
        One line naming the argument, its value and what is allowed.
    """
    time_mode = values.get('time_mode', time_mode)
    if 'composed' in values:
        composed = _flag('composed', values['composed'])
    check_time_mode(time_mode, with_plant, composed)
    namespace = _namespace(values.get('namespace', ''))
    if 'copies' in values:
        namespaces = tuple('/'.join(filter(None, (namespace, f'copy{k}')))
                           for k in range(1, _count('copies', values['copies']) + 1))
    else:
        namespaces = (namespace,)
    nodes = [(each, node) for each in namespaces for node in graph_nodes(with_plant)]
    parameters = {key: dict(node_parameters(key[1], time_mode)) for key in nodes}
    params_file = values.get('params_file', '').strip()
    if params_file:
        for key, share in split_params_file(params_file, nodes, time_mode).items():
            parameters[key].update(share)
    overrides = _argument_parameters(values)
    for (_, node), node_values in parameters.items():
        node_values.update(overrides.get(node.name, {}))
    return GraphPlan(time_mode, with_plant, composed, namespaces, parameters,
                     _log_level(values.get('log_level', '')))


def split_params_file(path, nodes, time_mode):
    """Each node's share of the parameter file ``path``, as rcl would apply it to that node.

    Parameters
    ----------
    path : str
        The file (``params_file``).
    nodes : sequence of (str, GraphNode)
        The graph's nodes by namespace.
    time_mode : str
        The graph's mode: a file may repeat the ``time_mode`` and ``use_sim_time`` the launch
        gives a node, not change them.

    Returns
    -------
    dict
        (namespace, GraphNode) -> {name: value}, typed as rcl types the file's values.

    Raises
    ------
    BringupError
        If the file cannot be read as a parameter file, has a section that applies to no node
        of the graph, sets a name that no node the section applies to declares, or changes the
        time base of a node.
    """
    problem = params_file_error(['--params-file', path])
    if problem is not None:
        # The nodes' own check of a --params-file, said of the launch argument.
        raise BringupError(f'params_file:={path} '
                           + problem.removeprefix(f'--params-file {path!r} '))
    with open(path, encoding='utf-8') as stream:
        document = parameter_files.load(stream)
    sections = list(parameter_files.sections(document))
    if not sections:
        raise BringupError(f'params_file:={path} has no {parameter_files.PARAMETERS_KEY} '
                           f'section: {PARAMS_FILE_FORM}')
    names = {full_name(namespace, node): (namespace, node) for namespace, node in nodes}
    declared = {node: declared_parameters(node) for node in dict.fromkeys(n for _, n in nodes)}
    unknown = []
    for pattern, parameters in sections:
        applying = [node for name, (_, node) in names.items()
                    if parameter_files.section_applies(pattern, name)]
        if not applying:
            raise BringupError(f'params_file:={path} has a section {pattern!r} that applies to '
                               f'no node of the graph {sorted(names)}: use "/**:" or the full '
                               f'name of a node')
        if not isinstance(parameters, dict):
            raise BringupError(f'params_file:={path} has a section {pattern!r} whose '
                               f'{parameter_files.PARAMETERS_KEY} is not a mapping: '
                               f'{PARAMS_FILE_FORM}')
        unknown += [name for name in parameter_files.flatten(parameters)
                    if not any(name in declared[node] for node in applying)
                    and name not in unknown]
    if unknown:
        listing = '; '.join(f'{node.name}: {sorted(known)}' for node, known in declared.items())
        raise BringupError(f'params_file:={path} sets {unknown}, which no node it applies to '
                           f"declares; the nodes' parameters: {listing}")
    shares = {}
    for name, (namespace, node) in names.items():
        share = {key: value for key, value in
                 (parameter_files.parameters_for(document, name) or {}).items()
                 if key in declared[node]}
        for fixed, value in node_parameters(node, time_mode).items():
            if fixed in share and share[fixed] != value:
                raise BringupError(f'params_file:={path} sets {fixed} to {share[fixed]!r} for '
                                   f'{name}, which the {time_mode} graph runs with {value!r}: '
                                   f'leave {fixed} out of the file')
        shares[namespace, node] = share
    return shares


def _argument_parameters(values):
    """Graph node name -> {parameter: value} of the arguments that set one parameter."""
    parameters = {}
    for name, (node, _, unit) in NUMBER_ARGUMENTS.items():
        text = values.get(name, '').strip()
        if text:
            parameters.setdefault(node, {})[name] = _number(name, text, unit)
    scenario = values.get('scenario', '').strip()
    if scenario:
        parameters.setdefault(contract.LOAD_PROFILE, {})['scenario'] = _scenario(scenario)
    return parameters


def _number(name, text, unit):
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise BringupError(f'{name}:={text} is not allowed: use a finite number ({unit}), or '
                           f"leave it out for the node's config file value")
    return value


def _scenario(text):
    if text in SCENARIO_NAMES:
        return text
    path = Path(text).expanduser()
    if path.suffix.lower() in FILE_EXTENSIONS and path.is_file():
        # Absolute: the load profile's working directory need not be the launch's.
        return str(path.resolve())
    raise BringupError(f'scenario:={text} is not allowed: use one of {list(SCENARIO_NAMES)} or '
                       f"the path of an existing {'/'.join(FILE_EXTENSIONS)} duty cycle "
                       f'(docs/scenario.md)')


def _log_level(text):
    level = text.strip().lower()
    if level and level not in LOG_LEVELS:
        raise BringupError(f"log_level:={text} is not allowed: use one of {list(LOG_LEVELS)}, "
                           "or '' for the nodes' default (info)")
    return level


def _namespace(text):
    namespace = text.strip().strip('/')
    if namespace and not _NAMESPACE.fullmatch(namespace):
        raise BringupError(f'namespace:={text} is not allowed: use names of letters, digits and '
                           "underscores separated by '/', none starting with a digit (e.g. "
                           "rig1 or lab/rig1), or '' for the root")
    return namespace


def _flag(name, text):
    value = text.strip().lower()
    if value not in ('true', 'false'):
        raise BringupError(f"{name}:={text} is not allowed: use 'true' or 'false'")
    return value == 'true'


def _count(name, text):
    try:
        value = int(text.strip())
    except ValueError:
        value = 0
    if value < 1:
        raise BringupError(f'{name}:={text} is not allowed: use a whole number >= 1')
    return value
