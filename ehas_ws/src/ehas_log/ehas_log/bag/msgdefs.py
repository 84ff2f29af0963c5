"""Message types: names, installed definitions (ros2msg text), type hashes and Python classes.

The concatenated definition follows rosbag2's ``LocalMessageDefinitionSource`` (Jazzy) byte for
byte: the top-level ``.msg`` file, then for every dependency not yet emitted (depth first, the
dependencies of one file in sorted order, because rosbag2 keeps them in a ``std::set``) a newline,
a line of 80 ``=``, a line ``MSG: pkg/Name`` and that file's text.
"""
import functools
import importlib
import json
import os
import re
import sys

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from .errors import BagSchemaError

DELIMITER = '=' * 80 + '\n'
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_RE = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
# Same pattern as rosbag2: the first token of a line that is followed by whitespace.
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_MAX_DEPTH = 50


def split_type(type_name):
    """Split a ROS interface name into ``(package, namespace, name)``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` or ``pkg/Name`` (namespace ``msg`` implied).

    Returns
    -------
    tuple of str
    """
    match = _TYPE_RE.match(type_name) if isinstance(type_name, str) else None
    if match is None:
        raise BagSchemaError(
            f'message type {type_name!r} is not a ROS interface name; allowed: '
            "'package/msg/Name' or 'package/Name'")
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def normalize_type(type_name):
    """Return the three-part name rosbag2 uses for schemas (``sensor_msgs/msg/JointState``)."""
    return '/'.join(split_type(type_name))


def share_directory(package):
    """Return the install ``share/<package>`` directory of an ament package.

    Uses ament_index_python; the pip-installed ROS wheels do not set ``AMENT_PREFIX_PATH``, so the
    interpreter prefix (the venv, which holds an ament resource index) is searched as well.
    """
    try:
        return get_package_share_directory(package)
    except (PackageNotFoundError, OSError, ValueError):
        marker = os.path.join(sys.prefix, 'share', 'ament_index', 'resource_index', 'packages',
                              package)
        if os.path.isfile(marker):
            return os.path.join(sys.prefix, 'share', package)
    raise BagSchemaError(
        f'package {package!r} is not installed (searched AMENT_PREFIX_PATH='
        f"{os.environ.get('AMENT_PREFIX_PATH', '')!r} and {sys.prefix!r})")


def _interface_file(type_name, extension):
    package, namespace, name = split_type(type_name)
    path = os.path.join(share_directory(package), namespace, name + extension)
    if not os.path.isfile(path):
        raise BagSchemaError(f'no definition file for {type_name!r}: {path} does not exist')
    return path


@functools.lru_cache(maxsize=None)
def _msg_text(type_name):
    with open(_interface_file(type_name, '.msg'), encoding='utf-8') as stream:
        return stream.read()


def _dependencies(text, package):
    found = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def message_definition(type_name):
    """Return the full ``ros2msg`` definition of a message type, as rosbag2 stores it.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` or ``pkg/Name``.

    Returns
    -------
    str
        Top-level ``.msg`` text followed by every dependency behind the 80-``=`` delimiter.
    """
    seen = set()

    def append(dep_type, depth):
        if depth <= 0:
            raise BagSchemaError(f'message definition of {type_name!r} nests deeper than '
                                 f'{_MAX_DEPTH} levels')
        text = _msg_text(dep_type)
        result = text
        for dependency in _dependencies(text, split_type(dep_type)[0]):
            if dependency not in seen:
                seen.add(dependency)
                result += '\n' + DELIMITER + f'MSG: {dependency}\n' + append(dependency, depth - 1)
        return result

    split_type(type_name)
    return append(type_name, _MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(type_name):
    """Return the ``RIHS01_...`` type hash from the installed type description (``.json``).

    Returns an empty string when the package ships no type description (rosbag2 then writes an
    empty ``topic_type_hash`` as well).
    """
    full_name = normalize_type(type_name)
    try:
        path = _interface_file(full_name, '.json')
    except BagSchemaError:
        return ''
    with open(path, encoding='utf-8') as stream:
        hashes = json.load(stream).get('type_hashes', [])
    for entry in hashes:
        if entry.get('type_name') == full_name:
            return entry.get('hash_string', '')
    return ''


@functools.lru_cache(maxsize=None)
def message_class(type_name):
    """Import the generated Python class of a message type (``sensor_msgs.msg.JointState``)."""
    package, namespace, name = split_type(type_name)
    try:
        module = importlib.import_module(f'{package}.{namespace}')
        return getattr(module, name)
    except (ImportError, AttributeError) as error:
        raise BagSchemaError(
            f'message type {type_name!r} has no installed Python class ({error}); install the '
            "package or decode with the schema text (decoder='mcap_ros2')") from error

