"""Checkpoint of a tuning run: atomic JSON after every iteration, exact resume.

A checkpoint holds the settings that define the run, the wall time so far and the optimiser's
complete state (:meth:`~ehas_pso_tuner.apso.SwarmOptimizer.state_dict`), so a run started again
with it continues with the next iteration and ends exactly as an uninterrupted run would.

Format (JSON): ``{"format": "ehas_pso_tuner.checkpoint", "version": 1, "settings": {...},
"elapsed_s": float, "optimizer": {...}}``; an infinite fitness is written as ``Infinity``
(Python's ``json`` extension, read back by Python's ``json``).
"""
import json
import os
import tempfile
from pathlib import Path

from ehas_pso_tuner.errors import TunerError

CHECKPOINT_FORMAT = 'ehas_pso_tuner.checkpoint'
CHECKPOINT_VERSION = 1


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` so that readers see the old file or the new one, never a part.

    The text goes to a temporary file in the same directory, is flushed to disk and then
    renamed over ``path`` (``os.replace`` is atomic on POSIX and Windows).

    Parameters
    ----------
    path : str or pathlib.Path
    text : str
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f'.{path.name}.',
                                             suffix='.tmp')
    try:
        with os.fdopen(descriptor, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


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
        'settings': settings.to_dict(), 'elapsed_s': elapsed_s,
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
        If the file cannot be read, is not a checkpoint of this format and version, or was
        written with other settings (the message names the first differing setting).
    """
    try:
        with open(path, encoding='utf-8') as stream:
            checkpoint = json.load(stream)
    except (OSError, json.JSONDecodeError) as error:
        raise TunerError(f'checkpoint {str(path)!r} cannot be read: {error}; delete it to '
                         'start afresh') from None
    if (not isinstance(checkpoint, dict) or checkpoint.get('format') != CHECKPOINT_FORMAT
            or checkpoint.get('version') != CHECKPOINT_VERSION):
        raise TunerError(f'checkpoint {str(path)!r} is not allowed: it is not a '
                         f'{CHECKPOINT_FORMAT} version {CHECKPOINT_VERSION} file')
    saved = checkpoint.get('settings', {})
    for key, value in settings.checkpoint_key().items():
        if saved.get(key) != value:
            raise TunerError(f'checkpoint {str(path)!r} was written with {key}='
                             f'{saved.get(key)!r}, which is not allowed to change on resume '
                             f'(now {value!r}): use the same settings or another checkpoint '
                             'path')
    return checkpoint
