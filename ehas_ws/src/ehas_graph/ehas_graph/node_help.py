"""``--help`` of the nodes: what a node is, how to start it and its parameters as it declares them.

``ros2 run <package> <node> --help`` and ``python -m <module> --help`` print the usage and exit 0
instead of starting the node (:func:`ehas_graph.runtime.run_node` asks :func:`help_requested`
first). The parameters are read from the node itself: :func:`print_help` makes it once with its
config file, in a process whose discovery is off (it sees nobody and nobody sees it), and lists
every parameter it declared with its type, its value, and the description, range, choices and
read-only flag of its descriptor. There is no second list that could drift from the code.
"""
import contextlib
import dataclasses
import importlib.util
import os
import sys
import textwrap
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

#: rcl_interfaces/msg/ParameterType -> the name the help prints.
_TYPE_NAMES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte[]', 6: 'bool[]',
               7: 'integer[]', 8: 'double[]', 9: 'string[]'}
_WIDTH = 100


@dataclasses.dataclass(frozen=True)
class NodeUsage:
    """What a node's ``--help`` says besides its parameters.

    Attributes
    ----------
    package, executable, module : str
        The ament package, its console entry point (``ros2 run``) and the module (``python -m``).
    summary : str
        What the node is, in one line.
    config : str
        Stem of the package's ``config/<config>.yaml`` ('' for none).
    docs : tuple of str
        The pages of ``docs/`` that describe it.
    """

    package: str
    executable: str
    module: str
    summary: str
    config: str = ''
    docs: tuple = ()

    def _source(self):
        # The package's source folder (ehas_ws/src/<package>) of an editable install.
        spec = importlib.util.find_spec(self.module)
        return Path(spec.origin).resolve().parents[1]

    def config_path(self):
        """The config file as installed (``share/<package>/config``), else the source tree's;
        None if the node has none or it is not found."""
        if not self.config:
            return None
        name = Path('config') / f'{self.config}.yaml'
        candidates = []
        try:
            candidates.append(Path(get_package_share_directory(self.package)) / name)
        except (KeyError, OSError):
            pass   # not in the ament index (AMENT_PREFIX_PATH unset): pip's layout, the source
        candidates += [Path(sys.prefix) / 'share' / self.package / name, self._source() / name]
        return next((path for path in candidates if path.is_file()), None)

    def doc_paths(self):
        """The docs pages, as paths in the repository when this is a checkout (else as named)."""
        repository = self._source().parents[2]
        return [str(repository / page) if (repository / page).is_file() else page
                for page in self.docs]


def help_requested(argv):
    """True if ``-h`` or ``--help`` is among the program's own arguments of ``argv`` (not
    among the ROS arguments between ``--ros-args`` and ``--``)."""
    in_ros_args = False
    for argument in argv[1:]:
        if argument == '--ros-args':
            in_ros_args = True
        elif argument == '--':
            in_ros_args = False
        elif not in_ros_args and argument in ('-h', '--help'):
            return True
    return False


def _value_text(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return '[' + ', '.join(_value_text(item) for item in list(value)) + ']'
    return repr(value)


def parameters_text(node, config):
    """The help's list of every parameter ``node`` declares.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, made with its config file.
    config : Path or None
        That file (named in the heading).

    Returns
    -------
    str
    """
    names = sorted(node.list_parameters([], 0).names)
    source = f'the values of {config}' if config is not None else 'the defaults'
    lines = textwrap.wrap(f'Parameters of {node.get_fully_qualified_name()} ({len(names)}; '
                          f'{source}):', _WIDTH, subsequent_indent='  ',
                          break_on_hyphens=False)
    for name, descriptor in zip(names, node.describe_parameters(names)):
        kind = _TYPE_NAMES.get(descriptor.type, 'not set')
        flags = ', read-only' if descriptor.read_only else ''
        lines.append(f'  {name} ({kind}{flags}) = {_value_text(node.get_parameter(name).value)}')
        details = [descriptor.description or "declared by rclpy on every node"]
        for limits in (*descriptor.floating_point_range, *descriptor.integer_range):
            details.append(f'range [{limits.from_value!r}, {limits.to_value!r}]')
        if descriptor.additional_constraints:
            details.append(descriptor.additional_constraints)
        lines += textwrap.wrap('; '.join(details), _WIDTH, initial_indent=' ' * 6,
                               subsequent_indent=' ' * 6, break_on_hyphens=False)
    return '\n'.join(lines)


def usage_text(usage, node):
    """The whole ``--help`` of a node: what it is, how to start it, its parameters, its docs.

    Parameters
    ----------
    usage : NodeUsage
    node : rclpy.node.Node
        The node, made with its config file.

    Returns
    -------
    str
    """
    config = usage.config_path()
    start = (f'  --ros-args --params-file {config}' if config is not None
             else '  --ros-args -p NAME:=VALUE')
    return '\n'.join([
        *textwrap.wrap(f'{usage.executable}: {usage.summary}', _WIDTH, break_on_hyphens=False),
        '',
        'usage:',
        f'  ros2 run {usage.package} {usage.executable} [--help] [--ros-args ...]',
        f'  python -m {usage.module} [--help] [--ros-args ...]',
        '',
        'Start it with its parameter file (each parameter below, with a comment):',
        start,
        '  then more --params-file FILE or -p NAME:=VALUE (later ones win), -r __ns:=/NS for a '
        'namespace.',
        '',
        parameters_text(node, config),
        '',
        'Documentation: ' + ', '.join(usage.doc_paths()),
    ])


#: ROS arguments of the process that makes nodes to describe them: what a node logs while it is
#: made (a switched use_sim_time, its scheduling) is no part of its help, and no log file is
#: written for it.
_QUIET = ('--disable-stdout-logs', '--disable-rosout-logs', '--disable-external-lib-logs')


@contextlib.contextmanager
def help_context(program, ros_arguments=()):
    """rclpy initialised with ``args`` for making nodes to describe, with discovery off.

    The nodes are made only to read their parameters: no other participant may see them (a
    graph on the same domain would find a second plant) and they must see nobody.

    Parameters
    ----------
    program : str
        Program name.
    ros_arguments : sequence of str
        ROS arguments of the process (after ``--ros-args``).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'OFF'
    rclpy.init(args=[program, '--ros-args', *_QUIET, *ros_arguments],
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def print_help(usage, make_node):
    """Print the ``--help`` of the node that ``make_node()`` makes; return exit status 0.

    Parameters
    ----------
    usage : NodeUsage
    make_node : callable
        Makes the node (as the program does after ``rclpy.init``); it gets the config file on
        the command line, so the values listed are the config file's.

    Returns
    -------
    int
        0.
    """
    config = usage.config_path()
    with help_context(usage.executable,
                      ['--params-file', str(config)] if config is not None else []):
        node = make_node()
        try:
            text = usage_text(usage, node)
        finally:
            node.destroy_node()
    print(text)
    return 0
