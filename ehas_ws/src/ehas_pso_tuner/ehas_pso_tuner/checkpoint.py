"""Checkpoint of a tuning run: atomic JSON after every iteration, exact resume.

A checkpoint holds the settings that define the run, the wall time so far and the optimiser's
complete state (:meth:`~ehas_pso_tuner.apso.SwarmOptimizer.state_dict`), so a run started again
with it continues with the next iteration and ends exactly as an uninterrupted run would.

Format (JSON): ``{"format": "ehas_pso_tuner.checkpoint", "version": 2, "settings": {...},
"rules_sha256": str, "elapsed_s": float, "optimizer": {...}}``; ``rules_sha256`` is the hash of the
rule table the run evaluates (``ehas_fuzzy_controller.fis.rules_sha256``), since the settings hold
only the ``rules_file`` path, under which another table may be found on resume; an infinite fitness
is written as ``Infinity`` (Python's ``json`` extension, read back by Python's ``json``). Every
field's key and type is checked before use. The package's other file input and output share this
module: :func:`atomic_write_text` (atomic, mode from the umask) and :func:`read_yaml` (regular
UTF-8 files only, duplicate keys refused).
"""
import json
import math
import numbers
import os
import tempfile
from pathlib import Path

import yaml

from ehas_fuzzy_controller.fis import rules_sha256
from ehas_pso_tuner.errors import TunerError, os_error_reason

CHECKPOINT_FORMAT = 'ehas_pso_tuner.checkpoint'
#: 2: the rule table's hash (``rules_sha256``) was added.
CHECKPOINT_VERSION = 2

_LIST = (list, 'a list')
_MAPPING = (dict, 'a mapping')
_INTEGER = (numbers.Integral, 'an integer')
_NUMBER = (numbers.Real, 'a number')
_OPTIONAL_LIST = ((list, type(None)), 'a list or null')
#: Key and type of every field a checkpoint must have, checked before any is used, so a damaged
#: or hand-edited file gives one message naming the field instead of a KeyError deep inside.
_CHECKPOINT_SCHEMA = {'format': (str, 'a string'), 'version': _INTEGER, 'settings': _MAPPING,
                      'rules_sha256': (str, 'a string'), 'elapsed_s': _NUMBER,
                      'optimizer': _MAPPING}
_OPTIMIZER_SCHEMA = {'algorithm': (str, 'a string'), 'settings': _MAPPING, 'bounds': _LIST,
                     'seed': _INTEGER, 'iteration': _INTEGER, 'unit_positions': _LIST,
                     'positions': _LIST, 'best_fitness': _NUMBER, 'best_position': _OPTIONAL_LIST,
                     'best_unit': _OPTIONAL_LIST, 'history': _LIST, 'rng': _MAPPING}


def _file_mode():
    """Mode of a new file under the current umask (``0o644`` for the usual ``022``).

    ``mkstemp`` creates files ``0o600`` whatever the umask; outputs should be as readable as
    the MCAPs and figures written with ``open``. Reading the umask means setting it, so it is
    set straight back.
    """
    umask = os.umask(0o077)
    os.umask(umask)
    return 0o666 & ~umask


def _check_schema(path, prefix, document, schema):
    """Refuse ``document`` unless it has every key of ``schema`` with a value of its type."""
    for key, (types, description) in schema.items():
        if key not in document:
            raise TunerError(f'checkpoint {str(path)!r} is not allowed: it has no field '
                             f'{prefix}{key}; delete it to start afresh')
        value = document[key]
        if isinstance(value, bool) or not isinstance(value, types):
            raise TunerError(f'checkpoint {str(path)!r} is not allowed: field {prefix}{key}='
                             f'{value!r:.60} is not {description}; delete it to start afresh')


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` so that readers see the old file or the new one, never a part.

    The text goes to a temporary file in the same directory, is flushed to disk and then
    renamed over ``path`` (``os.replace`` is atomic on POSIX and Windows).

    Parameters
    ----------
    path : str or pathlib.Path
    text : str

    Raises
    ------
    TunerError
        If the directory cannot be created or written (the message names the path).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.',
                                                 suffix='.tmp')
    except OSError as error:
        raise TunerError(f'output file {str(path)!r} cannot be written: {error.filename!r}: '
                         f'{os_error_reason(error)}; use a path in a writable directory') from None
    try:
        os.fchmod(descriptor, _file_mode())
        with os.fdopen(descriptor, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


class _UniqueKeyLoader(yaml.SafeLoader):
    """Safe YAML loader that refuses a mapping with the same key twice.

    PyYAML keeps the last of duplicated keys silently, so a setting written twice in a config
    would take effect without the user noticing which one.
    """

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f'duplicate key {key!r} (allowed: each key once)',
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _UniqueKeyLoader.construct_mapping)


def read_yaml(path, what='settings file'):
    """Read a YAML file safely, refusing non-regular files, binary content and duplicate keys.

    Parameters
    ----------
    path : str or pathlib.Path
    what : str
        What the file is, for messages (``'settings file'``).

    Returns
    -------
    object
        The document (None for an empty file).

    Raises
    ------
    TunerError
        If the file is missing, not a regular file (a FIFO would block), not UTF-8, not valid
        YAML or has a duplicated key.
    """
    if Path(path).exists() and not Path(path).is_file():
        raise TunerError(f'{what} {str(path)!r} is not allowed: it is not a regular file; use '
                         'a YAML file')
    try:
        with open(path, encoding='utf-8') as stream:
            return yaml.load(stream, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader)
    except OSError as error:
        raise TunerError(f'{what} {str(path)!r} cannot be read: {error.strerror}') from None
    except UnicodeDecodeError:
        raise TunerError(f'{what} {str(path)!r} is not allowed: it is not UTF-8 text; use a '
                         'YAML file') from None
    except yaml.YAMLError as error:
        detail = ' '.join(str(error).split())
        raise TunerError(f'{what} {str(path)!r} is not valid YAML: {detail}') from None


def write_checkpoint(path, settings, elapsed_s, optimizer):
    """Write the checkpoint of a run atomically.

    Parameters
    ----------
    path : str or pathlib.Path
    settings : ehas_pso_tuner.tuning.TuningSettings
    elapsed_s : float
        Wall time of the run so far (s), resumed sessions included.
    optimizer : ehas_pso_tuner.apso.SwarmOptimizer
    """
    atomic_write_text(path, json.dumps({
        'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION,
        'settings': settings.to_dict(), 'rules_sha256': rules_sha256(settings.rules),
        'elapsed_s': elapsed_s,
        'optimizer': optimizer.state_dict()}))


def read_checkpoint(path, settings):
    """Read a checkpoint and check that it belongs to a run of ``settings``.

    Parameters
    ----------
    path : str or pathlib.Path
    settings : ehas_pso_tuner.tuning.TuningSettings
        Must equal the checkpoint's settings in every entry of ``settings.checkpoint_key()``.

    Returns
    -------
    dict
        The checkpoint document (``elapsed_s``, ``optimizer``, ...).

    Raises
    ------
    TunerError
        If the file cannot be read, is not a checkpoint of this format and version, lacks a
        field or has one of the wrong type, or was written with other settings or another rule
        table (the message names the first missing, mistyped or differing field).
    """
    if not Path(path).is_file():
        raise TunerError(f'checkpoint {str(path)!r} is not allowed: it is not a regular file; '
                         'use a checkpoint file written by a tuning run')
    try:
        with open(path, encoding='utf-8') as stream:
            checkpoint = json.load(stream)
    except (OSError, ValueError) as error:
        # ValueError: json.JSONDecodeError and UnicodeDecodeError (a binary file).
        reason = error.strerror if isinstance(error, OSError) else f'not UTF-8 JSON ({error})'
        raise TunerError(f'checkpoint {str(path)!r} cannot be read: {reason}; delete it to '
                         'start afresh') from None
    if (not isinstance(checkpoint, dict) or checkpoint.get('format') != CHECKPOINT_FORMAT
            or checkpoint.get('version') != CHECKPOINT_VERSION):
        raise TunerError(f'checkpoint {str(path)!r} is not allowed: it is not a '
                         f'{CHECKPOINT_FORMAT} version {CHECKPOINT_VERSION} file; delete it '
                         'to start afresh')
    _check_schema(path, '', checkpoint, _CHECKPOINT_SCHEMA)
    _check_schema(path, 'optimizer.', checkpoint['optimizer'], _OPTIMIZER_SCHEMA)
    if not (math.isfinite(checkpoint['elapsed_s']) and checkpoint['elapsed_s'] >= 0.0):
        raise TunerError(f'checkpoint {str(path)!r} is not allowed: elapsed_s='
                         f'{checkpoint["elapsed_s"]!r} is not a finite number >= 0 s; delete it '
                         'to start afresh')
    saved = checkpoint['settings']
    for key, value in settings.checkpoint_key().items():
        if saved.get(key) != value:
            raise TunerError(f'checkpoint {str(path)!r} was written with {key}='
                             f'{saved.get(key)!r}, which is not allowed to change on resume '
                             f'(now {value!r}): use the same settings or another checkpoint '
                             'path')
    running = rules_sha256(settings.rules)
    if checkpoint['rules_sha256'] != running:
        raise TunerError(f'checkpoint {str(path)!r} was written with the rule table sha256 '
                         f'{checkpoint["rules_sha256"][:12]}, which is not allowed to change on '
                         f'resume (now {settings.rule_base}): use the table of the run or '
                         'another checkpoint path')
    return checkpoint
