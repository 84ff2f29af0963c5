"""What a node's command line and parameter files give it, checked before it runs.

rcl refuses a malformed ``--params-file`` with a multi-line parser error and silently keeps an
unknown ``-p`` name or a wrongly typed file value; :func:`run_node` uses these checks to refuse
each in one line that names the file or the parameter (``ehas_graph.runtime``).
"""
import os

import yaml

from ehas_graph import parameter_files


#: What a ``--params-file`` must look like (every refusal of one says it).
PARAMS_FILE_FORM = 'use a YAML file "<node>: {ros__parameters: {name: value}}"'


def _params_files(args):
    return [path for flag, path in zip(args, args[1:]) if flag == '--params-file']


def _parameter_overrides(args):
    """Names set with ``-p NAME:=VALUE`` (or ``--param``) among the ROS arguments of ``args``.

    A rule for a named node (``NODE:NAME:=VALUE``) is left to rcl: it may be for another node.
    """
    names, in_ros_args = [], False
    for flag, rule in zip(args, args[1:] + ['']):
        if flag == '--ros-args':
            in_ros_args = True
        elif flag == '--':
            in_ros_args = False
        elif in_ros_args and flag in ('-p', '--param') and ':=' in rule:
            name = rule.split(':=', 1)[0]
            if ':' not in name:
                names.append(name)
    return names


def params_file_error(args):
    """Why a ``--params-file`` of ``args`` cannot be loaded, or None if every one can.

    rcl refuses such a file inside ``rclpy.init`` with an ``RCLError`` traceback and log lines
    that name neither the problem nor what is allowed; this check comes first.

    Parameters
    ----------
    args : list of str
        Command line (``sys.argv``).

    Returns
    -------
    str or None
        One-line message naming the file, what is wrong and what is allowed.
    """
    allowed = PARAMS_FILE_FORM
    for path in _params_files(args):
        if not os.path.isfile(path):
            problem = 'does not exist' if not os.path.exists(path) else 'is not a regular file'
            return f'--params-file {path!r} {problem}: {allowed}'
        try:
            with open(path, encoding='utf-8') as stream:
                document = yaml.safe_load(stream)
        except OSError as error:
            return f'--params-file {path!r} cannot be read: {error.strerror}'
        except UnicodeDecodeError:
            return f'--params-file {path!r} is not UTF-8 text: {allowed}'
        except yaml.YAMLError as error:
            detail = ' '.join(str(error).split())
            return f'--params-file {path!r} is not valid YAML ({detail}): {allowed}'
        if not isinstance(document, dict):
            return f'--params-file {path!r} holds a {type(document).__name__}: {allowed}'
    return None


def _composed_sections(document, prefix=''):
    # parameter_files.sections on the composed tree (parameter_files.UnresolvedLoader), which keeps how each scalar was written.
    for key, value in document.value:
        if key.value == 'ros__parameters':
            yield prefix or '/', value
        elif isinstance(value, yaml.MappingNode):
            yield from _composed_sections(value, f"{prefix}/{str(key.value).strip('/')}")


def _file_types(parameters, prefix=''):
    # (dotted name, rcl type name, value as written) of every value of a composed
    # ros__parameters mapping; a sequence is typed by its first item (rcl refuses mixed and
    # empty ones itself).
    for key, value in parameters.value:
        name = f'{prefix}{key.value}'
        if isinstance(value, yaml.MappingNode):
            yield from _file_types(value, f'{name}.')
        elif isinstance(value, yaml.SequenceNode):
            items = value.value
            if items and all(isinstance(item, yaml.ScalarNode) for item in items):
                yield (name, f'{parameter_files.rcl_scalar_type(items[0])}_ARRAY',
                       '[' + ', '.join(repr(item.value) for item in items) + ']')
        else:
            yield name, parameter_files.rcl_scalar_type(value), repr(value.value)


def wrong_type_error(node, path):
    """Why ``--params-file path`` gives ``node`` a value of a type it does not declare, or None.

    rclpy refuses such a value when one file sets it. With several files rcl merges the values
    of a name into one variant that keeps the earlier file's typed slot as well, so a later
    ``leakage_opening: abc`` after the package's config file left the config's double in force
    (the plant started at the config's X0 without a word); every file is checked here.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, once every parameter is declared.
    path : str
        A parameter file that rcl has accepted.

    Returns
    -------
    str or None
        One-line message naming the file, the parameter, the value and the declared type.
    """
    with open(path, encoding='utf-8') as stream:
        document = yaml.compose(stream, Loader=parameter_files.UnresolvedLoader)
    node_name = node.get_fully_qualified_name()
    for pattern, parameters in _composed_sections(document):
        if not (parameter_files.section_applies(pattern, node_name) and isinstance(parameters, yaml.MappingNode)):
            continue
        for name, given, written in _file_types(parameters):
            if not node.has_parameter(name):
                continue
            declared = node.get_parameter(name).type_.name
            if declared != 'NOT_SET' and given != declared:
                return (f'--params-file {path!r} sets {name} to {written} (type {given}), which '
                        f'node {node_name} declares as {declared}: give a {declared} value')
    return None


def undeclared_parameters_error(node, args):
    """Why a ``--params-file`` or ``-p`` of ``args`` does not fit ``node``, or None if all do.

    rcl silently ignores a name the node never declares (a misspelt parameter would leave its
    default in place) and a file whose sections name other nodes; both are refused here, and so
    is a value of the wrong type in any of several files (:func:`wrong_type_error`; with one
    file rclpy's ``declare_parameter`` refuses it, ``ParameterException``).

    Parameters
    ----------
    node : rclpy.node.Node
        The node, once every parameter is declared.
    args : list of str
        Command line (files that rcl has accepted).

    Returns
    -------
    str or None
        One-line message naming the file, the names and what is allowed.
    """
    node_name = node.get_fully_qualified_name()
    for path in _params_files(args):
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
        sections = list(parameter_files.sections(document))
        applying = [parameters for pattern, parameters in sections
                    if parameter_files.section_applies(pattern, node_name)]
        if not applying:
            return (f'--params-file {path!r} has no section for node {node_name} (it has '
                    f'{[pattern for pattern, _ in sections]}): use "{node_name}:" or "/**:"')
        names = {name for parameters in applying if isinstance(parameters, dict)
                 for name in parameter_files.flatten(parameters)}
        unknown = sorted(name for name in names if not node.has_parameter(name))
        if unknown:
            known = sorted(node.list_parameters([], 0).names)
            return (f'--params-file {path!r} sets {unknown}, which node {node_name} does not '
                    f'have; its parameters: {known}')
        problem = wrong_type_error(node, path)
        if problem is not None:
            return problem
    unknown = sorted({name for name in _parameter_overrides(args) if not node.has_parameter(name)})
    if unknown:
        known = sorted(node.list_parameters([], 0).names)
        return f'-p sets {unknown}, which node {node_name} does not have; its parameters: {known}'
    return None
