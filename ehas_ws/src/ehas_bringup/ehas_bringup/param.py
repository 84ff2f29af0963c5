"""``param``: get, set, list, describe, dump and load the parameters of any running ROS 2 node.

Same semantics as ``ros2 param get/set/list/describe/dump/load`` for machines without the ros2 CLI,
over the standard rcl_interfaces services every node offers (``<node>/list_parameters``,
``get_parameters``, ``set_parameters``, ``describe_parameters``, ``get_parameter_types``).
Values given to ``set`` are parsed as YAML exactly as ``ros2 param set`` parses them (``1`` is an
integer, ``1.0`` a double, ``true`` a bool, ``[1.0, 2.0]`` a double array, anything else a
string). Exit codes: 0 success, 1 refused or failed request, 2 usage error, 3 node not reachable.

Examples::

    param list /fuzzy_controller --param-type
    param get /fuzzy_controller error_gain
    param set /fuzzy_controller error_gain 12.5
    param describe /plant leakage_opening
    param dump /copy1/plant --timeout 20 > plant.yaml
    param load /copy1/fuzzy_controller best_gains.yaml

Options may come before or after the verb. ``load`` sets the parameters a ``--params-file`` YAML
gives the node (its ``/**`` entry, then its own, as ``ros2 param load``) one by one and reports
each; it exits 1 if the node refused any.
"""
import argparse
import math
import os
import re
import sys

import rclpy
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions

from ehas_bringup.errors import BringupError
from ehas_graph import parameter_files
from ehas_graph.runtime import make_executor, stop_signals
from ehas_pso_tuner.graph.parameters import answer

#: Exit codes of the tool.
EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_UNREACHABLE = 3

TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: 'not set',
    ParameterType.PARAMETER_BOOL: 'boolean',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'boolean array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
}


class ParamToolError(BringupError):
    """A request the tool could not complete; ``exit_code`` is the exit status to use (see the
    module doc)."""

    def __init__(self, message, exit_code=EXIT_FAILED):
        super().__init__(message)
        self.exit_code = exit_code


def resolve_node_name(name):
    """Return the fully qualified node name (``plant`` -> ``/plant``, ``a/plant`` -> ``/a/plant``).

    Raises
    ------
    ParamToolError
        If ``name`` is empty or not a valid ROS name.
    """
    full = '/' + name.strip().strip('/')
    if full == '/' or not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', full):
        raise ParamToolError(f'node name {name!r} is not valid: use [/namespace/]node_name, '
                             f'e.g. /fuzzy_controller or /copy1/plant', EXIT_USAGE)
    return full


def parse_value(text):
    """Parse a command-line value like ``ros2 param set`` (YAML typing).

    Parameters
    ----------
    text : str
        The value as typed; a list mixing element types stays a string, as in ``ros2 param``.

    Returns
    -------
    rcl_interfaces.msg.ParameterValue

    Raises
    ------
    ParamToolError
        If ``text`` is not valid YAML (e.g. ``a: b: c``).
    """
    try:
        return get_parameter_value(text)
    except yaml.YAMLError as exc:
        raise ParamToolError(f'value {text!r} is not valid YAML ({exc.__class__.__name__}); '
                             f'quote it to set a string', EXIT_USAGE) from exc


def python_value(parameter_value):
    """Return the Python value held by a ``ParameterValue`` (``None`` if not set)."""
    value = parameter_value_to_python(parameter_value)
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        value = list(value.tolist() if hasattr(value, 'tolist') else value)
    return value


def format_get(parameter_value, hide_type=False):
    """Return the ``get`` output line for ``parameter_value``.

    Parameters
    ----------
    parameter_value : rcl_interfaces.msg.ParameterValue
    hide_type : bool
        Print only the value (``ros2 param get --hide-type``).
    """
    if parameter_value.type == ParameterType.PARAMETER_NOT_SET:
        return 'Parameter not set.'
    text = str(python_value(parameter_value))
    if hide_type:
        return text
    type_name = TYPE_NAMES[parameter_value.type]
    return f'{type_name[0].upper()}{type_name[1:]} value is: {text}'


def format_describe(descriptor):
    """Return the ``describe`` output block for one ``ParameterDescriptor``."""
    lines = [f'Parameter name: {descriptor.name}',
             f'  Type: {TYPE_NAMES.get(descriptor.type, descriptor.type)}']
    if descriptor.description:
        lines.append(f'  Description: {descriptor.description}')
    constraints = []
    if descriptor.additional_constraints:
        constraints.append(f'    Additional constraints: {descriptor.additional_constraints}')
    for rng in descriptor.floating_point_range:
        constraints += [f'    Min value: {rng.from_value}', f'    Max value: {rng.to_value}',
                        f'    Step: {rng.step}']
    for rng in descriptor.integer_range:
        constraints += [f'    Min value: {rng.from_value}', f'    Max value: {rng.to_value}',
                        f'    Step: {rng.step}']
    if descriptor.read_only:
        constraints.append('    Read only: true')
    if descriptor.dynamic_typing:
        constraints.append('    Dynamic typing: true')
    if constraints:
        lines += ['  Constraints:'] + constraints
    return '\n'.join(lines)


def dump_yaml(node_name, names, values):
    """Return a ``--params-file`` YAML document of ``names`` -> ``values`` for ``node_name``.

    Parameters
    ----------
    node_name : str
        Fully qualified node name (the document's top key, like ``ros2 param dump``).
    names : sequence of str
        Parameter names (dotted names become nested keys).
    values : sequence of rcl_interfaces.msg.ParameterValue
    """
    values = {name: python_value(value)
              for name, value in sorted(zip(names, values), key=lambda item: item[0])
              if value.type != ParameterType.PARAMETER_NOT_SET}
    return parameter_files.dump(node_name, values)


class ParamClient:
    """Synchronous parameter requests to one remote node through rclpy's AsyncParameterClient.

    Parameters
    ----------
    node : rclpy.node.Node
        Local node that owns the service clients (they live as long as it does: rclpy's
        AsyncParameterClient cannot destroy them).
    remote_node : str
        Name of the node to talk to (namespace + name).
    timeout : float
        Seconds to wait for the services and for each answer, s.
    executor : rclpy.executors.Executor, optional
        Executor that spins ``node`` while waiting (default: the node's executor, else a new
        events executor). Nobody else may spin ``node`` while a request runs.
    """

    def __init__(self, node, remote_node, timeout=5.0, executor=None):
        self.node = node
        self.remote_node = resolve_node_name(remote_node)
        self.timeout = float(timeout)
        self._client = AsyncParameterClient(node, self.remote_node)
        self._services_ready = False
        if executor is None:
            executor = node.executor
        if executor is None:
            executor = make_executor(context=node.context)
            executor.add_node(node)
        # Held strongly: a node refers to its executor only weakly.
        self.executor = executor

    def _unreachable(self, what):
        domain = os.environ.get('ROS_DOMAIN_ID', '0 (unset)')
        discovery = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET (unset)')
        return ParamToolError(
            f'node {self.remote_node} did not answer {what} within {self.timeout:g} s: it may '
            f'not be running, or it runs on another ROS_DOMAIN_ID (here ROS_DOMAIN_ID={domain}, '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={discovery})', EXIT_UNREACHABLE)

    def _call(self, send, what):
        if not self._services_ready:
            if not self._client.wait_for_services(timeout_sec=self.timeout):
                raise self._unreachable('on its parameter services')
            self._services_ready = True
        response = answer(self.executor, send, self.timeout)
        if response is None:
            raise self._unreachable(f'a {what} request')
        return response

    def list(self):
        """Return the sorted parameter names of the remote node."""
        return sorted(self._call(self._client.list_parameters, 'list_parameters').result.names)

    def _per_name(self, request, what, names, field, empty):
        items = list(getattr(self._call(lambda: request(list(names)), what), field))
        if len(items) == len(names):
            return items
        # rclpy answers with an empty list when any requested name is undeclared: ask one by one.
        if len(names) == 1:
            return [empty()]
        return [self._per_name(request, what, [name], field, empty)[0] for name in names]

    def get(self, names):
        """Return the ``ParameterValue`` of each of ``names`` (type NOT_SET if undeclared)."""
        return self._per_name(self._client.get_parameters, 'get_parameters', names, 'values',
                              ParameterValue)

    def types(self, names):
        """Return the ``ParameterType`` code of each of ``names`` (NOT_SET if undeclared)."""
        return self._per_name(self._client.get_parameter_types, 'get_parameter_types', names,
                              'types', lambda: ParameterType.PARAMETER_NOT_SET)

    def describe(self, names):
        """Return the ``ParameterDescriptor`` of each of ``names`` (empty if undeclared)."""
        return self._per_name(self._client.describe_parameters, 'describe_parameters', names,
                              'descriptors', ParameterDescriptor)

    def set(self, values):
        """Set parameters through SetParameters; return one ``SetParametersResult`` per entry.

        Parameters
        ----------
        values : mapping
            Name -> ``rcl_interfaces.msg.ParameterValue``.
        """
        parameters = [ParameterMsg(name=name, value=value) for name, value in values.items()]
        return list(self._call(lambda: self._client.set_parameters(parameters),
                               'set_parameters').results)


def build_parser():
    """Return the command-line parser of the tool."""
    parser = argparse.ArgumentParser(
        prog='param', description=__doc__.split('\n\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='Exit codes: 0 success, 1 refused or failed, 2 usage error, 3 node not reachable.')
    timeout_help = 'seconds to wait for the node and each answer (default 5)'
    parser.add_argument('--timeout', type=float, default=5.0, help=timeout_help)
    # The same option after the verb (`param dump NODE --timeout 20`); SUPPRESS keeps the value
    # given before the verb when it is not repeated.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument('--timeout', type=float, default=argparse.SUPPRESS, help=timeout_help)
    sub = parser.add_subparsers(dest='verb', required=True, parser_class=_subparser(common))
    p = sub.add_parser('list', help='list the parameter names of a node')
    p.add_argument('node_name')
    p.add_argument('--param-type', action='store_true', help='print each parameter type')
    p.add_argument('--filter', help='only names matching this regular expression')
    p = sub.add_parser('get', help='print a parameter value')
    p.add_argument('node_name')
    p.add_argument('parameter_name')
    p.add_argument('--hide-type', action='store_true', help='print only the value')
    p = sub.add_parser('set', help='set a parameter (value parsed as YAML like ros2 param set)')
    p.add_argument('node_name')
    p.add_argument('parameter_name')
    p.add_argument('value')
    p = sub.add_parser('describe', help='print the descriptors of parameters')
    p.add_argument('node_name')
    p.add_argument('parameter_names', nargs='+')
    p = sub.add_parser('dump', help='print all parameters as a --params-file YAML document')
    p.add_argument('node_name')
    p = sub.add_parser('load', help='set the parameters a --params-file YAML gives the node')
    p.add_argument('node_name')
    p.add_argument('parameter_file')
    return parser


def _subparser(common):
    def make(**kwargs):
        return argparse.ArgumentParser(parents=[common], **kwargs)
    return make


def file_parameters(path, node_name):
    """Name -> ParameterValue that a ``--params-file`` YAML gives ``node_name``.

    Every section that applies to the node (``/**``, its own name, split names, wildcards), in
    file order, later ones winning, as rcl applies them (:mod:`ehas_graph.parameter_files`).

    Raises
    ------
    ParamToolError
        Unreadable or malformed file, or no entry for the node (exit code 2).
    """
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ParamToolError(f'{path}: cannot be read as a parameter file ({exc})',
                             EXIT_USAGE) from None
    if not isinstance(document, dict):
        raise ParamToolError(f'{path}: holds a {type(document).__name__}, not a mapping of node '
                             'names to {ros__parameters: {...}}', EXIT_USAGE)
    for key, entry in document.items():
        if not isinstance(entry, dict):
            raise ParamToolError(f'{path}: entry {key!r} has no ros__parameters mapping',
                                 EXIT_USAGE)
    values = parameter_files.parameters_for(document, node_name)
    if values is None:
        found = [pattern for pattern, _ in parameter_files.sections(document)]
        raise ParamToolError(f'{path}: no entry for {node_name} (nor /**); entries: {found}',
                             EXIT_USAGE)
    try:
        return {name: Parameter(name, value=value).get_parameter_value()
                for name, value in values.items()}
    except (TypeError, ValueError) as exc:
        raise ParamToolError(f'{path}: {exc}', EXIT_USAGE) from None


def run(args, client, out=sys.stdout, err=sys.stderr):
    """Execute one parsed command against ``client``; return the exit code."""
    if args.verb == 'list':
        names = client.list()
        if args.filter:
            try:
                pattern = re.compile(args.filter)
            except re.error as exc:
                raise ParamToolError(f'--filter {args.filter!r} is not a regular expression: '
                                     f'{exc}', EXIT_USAGE) from exc
            names = [n for n in names if pattern.search(n)]
        types = client.types(names) if args.param_type and names else []
        for i, name in enumerate(names):
            suffix = f' (type: {TYPE_NAMES.get(types[i], types[i])})' if types else ''
            print(f'  {name}{suffix}', file=out)
        return EXIT_OK
    if args.verb == 'get':
        (value,) = client.get([args.parameter_name])
        print(format_get(value, args.hide_type), file=out)
        return EXIT_OK if value.type != ParameterType.PARAMETER_NOT_SET else EXIT_FAILED
    if args.verb == 'set':
        (result,) = client.set({args.parameter_name: parse_value(args.value)})
        if result.successful:
            print('Set parameter successful' + (f': {result.reason}' if result.reason else ''),
                  file=out)
            return EXIT_OK
        print('Setting parameter failed' + (f': {result.reason}' if result.reason else ''),
              file=err)
        return EXIT_FAILED
    if args.verb == 'describe':
        descriptors = client.describe(args.parameter_names)
        types = client.types(args.parameter_names)
        status = EXIT_OK
        for name, descriptor, type_code in zip(args.parameter_names, descriptors, types):
            if type_code == ParameterType.PARAMETER_NOT_SET:
                print(f'Parameter not set: {name}', file=err)
                status = EXIT_FAILED
                continue
            print(format_describe(descriptor), file=out)
        return status
    if args.verb == 'load':
        status = EXIT_OK
        for name, value in file_parameters(args.parameter_file, client.remote_node).items():
            (result,) = client.set({name: value})
            reason = f': {result.reason}' if result.reason else ''
            if result.successful:
                print(f'Set parameter {name} successful{reason}', file=out)
            else:
                print(f'Set parameter {name} failed{reason}', file=err)
                status = EXIT_FAILED
        return status
    names = client.list()
    print(dump_yaml(client.remote_node, names, client.get(names)), end='', file=out)
    return EXIT_OK


def execute(node, args, out=sys.stdout, err=sys.stderr):
    """Run one parsed command through ``node`` (any rclpy node); return the exit code.

    Errors are printed to ``err`` as ``param: <message>``, as the command line prints them.
    """
    try:
        return run(args, ParamClient(node, args.node_name, args.timeout), out, err)
    except ParamToolError as exc:
        print(f'param: {exc}', file=err)
        return exc.exit_code


def main(argv=None):
    """Entry point of ``param`` (see the module doc)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.timeout > 0 or not math.isfinite(args.timeout):
        parser.error(f'--timeout {args.timeout} is not allowed: use a positive number of seconds')
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        with stop_signals():
            node = rclpy.create_node(f'param_tool_{os.getpid()}', start_parameter_services=False)
            return execute(node, args)
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
