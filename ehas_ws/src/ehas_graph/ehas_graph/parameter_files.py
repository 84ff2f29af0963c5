"""ROS 2 parameter files: the one reader, flattener and writer of the workspace.

A parameter file is YAML ``<node name>: {ros__parameters: {name: value}}``; the node name may be
split over nested keys (``g1: {plant: {ros__parameters: ...}}`` is ``/g1/plant``) and may use
rcl's wildcards (``/**`` any node, ``*`` one name token). Nested mappings under
``ros__parameters`` are dotted names (``a: {b: 1}`` is ``a.b``). This module reads them as rcl
does and writes what rcl reads; the nodes' argument checks, ``scripts/param load``/``dump``, the
launcher's generated override files, the tuner's settings files and ``best_gains.yaml`` all go
through it.
"""
import re

import yaml

PARAMETERS_KEY = 'ros__parameters'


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
    """
    return yaml.safe_dump({node_name: {PARAMETERS_KEY: nest(dict(parameters))}},
                          default_flow_style=False, sort_keys=False)
