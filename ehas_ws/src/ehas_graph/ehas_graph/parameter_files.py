"""ROS 2 parameter files: the one reader, flattener and writer of the workspace.

A parameter file is YAML ``<node name>: {ros__parameters: {name: value}}``; the node name may be
split over nested keys (``g1: {plant: {ros__parameters: ...}}`` is ``/g1/plant``) and may use
rcl's wildcards (``/**`` any node, ``*`` one name token). Nested mappings under
``ros__parameters`` are dotted names (``a: {b: 1}`` is ``a.b``). This module reads them as rcl
does and writes what rcl reads; the nodes' argument checks, ``scripts/param load``/``dump``, the
launcher's generated override files, the launch files' ``params_file``, the tuner's settings
files and ``best_gains.yaml`` all go through it.

rcl types a plain scalar by its own rules, not YAML's (:func:`rcl_plain_type`): PyYAML reads
``8e-5`` as a string and ``y`` as one too, rcl as a double and a bool. :func:`load` reads a file
with rcl's types and :func:`dump` quotes every string rcl would read as something else, so a
file that passes through this module (the launch files split a user's file per node) gives
each value the type rcl would have given it.
"""
import re

import yaml

PARAMETERS_KEY = 'ros__parameters'

#: rcl's YAML scalars (rcl_yaml_param_parser's get_value): an unquoted scalar is a bool if it is
#: one of these words, else an integer if strtol(value, 0) reads all of it, else a double if
#: strtod does (or a YAML .nan/.inf), else a string.
_RCL_TRUE = frozenset('y Y yes Yes YES true True TRUE on On ON'.split())
_RCL_BOOLS = _RCL_TRUE | frozenset('n N no No NO false False FALSE off Off OFF'.split())
_RCL_INTEGER = re.compile(r'\s*[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_RCL_DOUBLE = re.compile(
    r'\s*[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
    r'([pP][+-]?\d+)?|inf(inity)?|nan(\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_RCL_YAML_SPECIALS = {'.nan': 'nan', '.NaN': 'nan', '.NAN': 'nan', '.inf': 'inf', '.Inf': 'inf',
                      '.INF': 'inf', '+.inf': 'inf', '+.Inf': 'inf', '+.INF': 'inf',
                      '-.inf': '-inf', '-.Inf': '-inf', '-.INF': '-inf'}


def rcl_plain_type(text):
    """The parameter type name (``'BOOL'``, ``'INTEGER'``, ``'DOUBLE'``, ``'STRING'``) rcl gives
    the unquoted YAML scalar ``text``."""
    if text in _RCL_BOOLS:
        return 'BOOL'
    if _RCL_INTEGER.fullmatch(text):
        return 'INTEGER'
    if text in _RCL_YAML_SPECIALS or _RCL_DOUBLE.fullmatch(text):
        return 'DOUBLE'
    return 'STRING'


def rcl_scalar_type(scalar):
    """The parameter type name rcl gives the composed YAML ``scalar`` (a ``yaml.ScalarNode`` of
    :class:`UnresolvedLoader`): a quoted or ``!!str`` scalar is a string, else
    :func:`rcl_plain_type`."""
    if scalar.style in ("'", '"') or scalar.tag == 'tag:yaml.org,2002:str':
        return 'STRING'
    return rcl_plain_type(scalar.value)


def _rcl_value(scalar):
    """The Python value rcl reads from the composed ``scalar``."""
    kind, text = rcl_scalar_type(scalar), scalar.value
    if kind == 'BOOL':
        return text in _RCL_TRUE
    if kind == 'INTEGER':
        # strtol with base 0: 0x.. is hexadecimal, a leading 0 octal.
        digits = text.strip().lstrip('+-')
        sign = -1 if text.strip().startswith('-') else 1
        if digits[:2] in ('0x', '0X'):
            return sign * int(digits[2:], 16)
        return sign * int(digits, 8 if digits.startswith('0') else 10)
    if kind == 'DOUBLE':
        text = _RCL_YAML_SPECIALS.get(text, text).strip()
        if 'x' in text.lower():
            return float.fromhex(text)
        return float(re.sub(r'(?i)^([+-]?nan)\(.*\)$', r'\1', text))
    return text


class UnresolvedLoader(yaml.SafeLoader):
    """Composes without resolving plain scalars: a scalar's tag stays empty unless the file
    gives one (``!!str``), so that rcl's own typing can be applied (:func:`rcl_scalar_type`)."""

    def resolve(self, kind, value, implicit):
        return '' if kind is yaml.ScalarNode else super().resolve(kind, value, implicit)


def _rcl_document(node):
    # Keys stay the text written (rcl reads node and parameter names as strings).
    if isinstance(node, yaml.MappingNode):
        return {str(key.value): _rcl_document(value) for key, value in node.value}
    if isinstance(node, yaml.SequenceNode):
        return [_rcl_document(item) for item in node.value]
    return _rcl_value(node)


def load(stream):
    """Read a parameter file's document with the types rcl gives its values.

    Parameters
    ----------
    stream : str or file
        The YAML text.

    Returns
    -------
    object
        The document (a dict for a parameter file; None for an empty one); ``8e-5`` is a float,
        ``0x10`` an int, ``on`` a bool, a quoted value a string, as rcl reads them.

    Raises
    ------
    yaml.YAMLError
        If the text is not YAML.
    """
    node = yaml.compose(stream, Loader=UnresolvedLoader)
    return None if node is None else _rcl_document(node)


def sections(document, prefix=''):
    """Yield ``(node name pattern, parameters mapping)`` for every section of a parameter file.

    Parameters
    ----------
    document : dict
        The file's YAML document.
    prefix : str
        Node-name prefix of ``document`` (for the recursion over split names).
    """
    for key, value in document.items():
        if key == PARAMETERS_KEY:
            yield prefix or '/', value
        elif isinstance(value, dict):
            yield from sections(value, f"{prefix}/{str(key).strip('/')}")


def section_applies(pattern, node_name):
    """Whether a section's node name ``pattern`` (rcl wildcards) applies to ``node_name``.

    Parameters
    ----------
    pattern : str
        Fully qualified pattern from :func:`sections`, e.g. ``'/**'`` or ``'/g1/plant'``.
    node_name : str
        Fully qualified node name, e.g. ``'/g1/plant'``.
    """
    # rcl's node-name wildcards: '*' is one name token, '**' any number of them.
    regex = ''.join('(/[^/]+)*' if token == '**' else '/[^/]+' if token == '*'
                    else '/' + re.escape(token) for token in pattern.split('/')[1:])
    return re.fullmatch(regex, node_name) is not None


def flatten(parameters, prefix=''):
    """``{dotted name: value}`` of a ``ros__parameters`` mapping (nested mappings are dotted)."""
    flat = {}
    for key, value in parameters.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def nest(flat):
    """The ``ros__parameters`` mapping of ``{dotted name: value}`` (inverse of :func:`flatten`)."""
    nested = {}
    for name, value in flat.items():
        branch = nested
        *parents, leaf = name.split('.')
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = value
    return nested


def parameters_for(document, node_name):
    """The flat values a node of that name takes from a file, as rcl applies them.

    Every section that applies, in file order, later ones overriding earlier ones (so a
    ``/**`` section first and the node's own after it gives the node's own values precedence).

    Parameters
    ----------
    document : dict
        The file's YAML document.
    node_name : str
        Fully qualified node name (a missing leading slash is added).

    Returns
    -------
    dict or None
        ``{dotted name: value}``; None if no section applies.
    """
    node_name = '/' + node_name.lstrip('/')
    values, found = {}, False
    for pattern, parameters in sections(document):
        if isinstance(parameters, dict) and section_applies(pattern, node_name):
            values.update(flatten(parameters))
            found = True
    return values if found else None


def dump(node_name, parameters):
    """YAML text of a parameter file with one section.

    Parameters
    ----------
    node_name : str
        Section key: a node name or ``'/**'``.
    parameters : dict
        ``{name: value}``; dotted names become nested keys.

    Returns
    -------
    str
        YAML in which a string that rcl would read as another type (``'y'``, ``'8e-5'``) is
        quoted.
    """
    return yaml.dump({node_name: {PARAMETERS_KEY: nest(dict(parameters))}}, Dumper=_RclDumper,
                     default_flow_style=False, sort_keys=False)


class _RclDumper(yaml.SafeDumper):
    """PyYAML's safe dumper, quoting the strings rcl would not read as strings."""


def _represent_string(dumper, text):
    style = "'" if rcl_plain_type(text) != 'STRING' else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', text, style=style)


_RclDumper.add_representer(str, _represent_string)
