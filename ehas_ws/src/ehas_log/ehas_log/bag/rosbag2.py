"""rosbag2 bag directories: ``metadata.yaml`` beside ``<name>_0.mcap``.

That is the layout ``ros2 bag record -s mcap -o <name>`` writes and ``ros2 bag info/play`` and
rosbags' rosbag2 ``Reader`` open. The recorder writes ``metadata.yaml`` when it finalises the
file, as rosbag2 does; a recording killed before that is a directory with the ``.mcap`` alone,
which the readers here still open (``--recover``) and ``scripts/repair`` turns into a complete
bag.
"""
import os

import yaml

from .errors import BagError, BagFormatError

METADATA_FILE = 'metadata.yaml'
#: Top-level key of rosbag2's ``metadata.yaml`` (``rosbag2_storage::MetadataIo``).
METADATA_KEY = 'rosbag2_bagfile_information'
STORAGE_SUFFIX = '.mcap'


def storage_file_name(directory):
    """Name of the (single) storage file of a bag directory: ``<directory name>_0.mcap``."""
    return os.path.basename(os.path.normpath(os.fspath(directory))) + '_0' + STORAGE_SUFFIX


def create_directory(directory):
    """Create a new bag directory; :class:`BagError` if it exists or cannot be created."""
    try:
        os.mkdir(directory)
    except FileExistsError:
        raise BagError(f'output {directory!r} already exists; choose another bag directory '
                       'name') from None
    except FileNotFoundError:
        raise BagError(f'output directory {os.path.dirname(os.path.abspath(directory))!r} '
                       'does not exist') from None
    except OSError as error:
        raise BagError(f'output {directory!r} cannot be created ({error.strerror}); choose a '
                       'writable path') from None


def write_metadata_file(directory, serialized_metadata):
    """Write ``metadata.yaml`` of a bag directory from the rosbag2 metadata YAML text.

    Written under a temporary name and renamed, so a reader never sees half a file.
    """
    document = {METADATA_KEY: yaml.safe_load(serialized_metadata)}
    path = os.path.join(directory, METADATA_FILE)
    temporary = os.path.join(directory, f'.{METADATA_FILE}.part')
    try:
        with open(temporary, 'w', encoding='utf-8') as stream:
            yaml.safe_dump(document, stream, sort_keys=False, default_flow_style=False)
        os.replace(temporary, path)
    except OSError as error:
        raise BagError(f'{path} cannot be written ({error.strerror}); the recording itself is '
                       f'complete in {directory}') from None
    return path


def storage_file(directory):
    """The ``.mcap`` file of a bag directory.

    With ``metadata.yaml`` the file it names (one; split bags are refused), else the single
    ``.mcap`` in the directory (a recording killed before it was finalised).

    Raises
    ------
    BagFormatError
        Not a bag directory, a storage other than MCAP, or an unreadable ``metadata.yaml``.
    BagError
        A split bag (several files) or several ``.mcap`` files without ``metadata.yaml``.
    """
    directory = os.fspath(directory)
    metadata_path = os.path.join(directory, METADATA_FILE)
    if os.path.lexists(metadata_path):
        return os.path.join(directory, _named_file(metadata_path))
    found = sorted(name for name in os.listdir(directory) if name.endswith(STORAGE_SUFFIX))
    if len(found) == 1:
        return os.path.join(directory, found[0])
    if not found:
        raise BagFormatError(f'{directory}: a directory without {METADATA_FILE} or .mcap file; '
                             'give an MCAP file or a rosbag2 bag directory')
    raise BagError(f'{directory}: {len(found)} .mcap files {found} and no {METADATA_FILE}; '
                   'give one of the files')


def _named_file(metadata_path):
    if not os.path.isfile(metadata_path):
        raise BagFormatError(f'{metadata_path}: not a regular file')
    try:
        with open(metadata_path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise BagFormatError(f'{metadata_path}: not a rosbag2 metadata file '
                             f'({type(error).__name__})') from None
    info = document.get(METADATA_KEY) if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagFormatError(f'{metadata_path}: no {METADATA_KEY!r} mapping; not a rosbag2 '
                             'metadata file')
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagFormatError(f'{metadata_path}: storage {storage!r}; only MCAP bags (storage '
                             "'mcap') are read here")
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not all(isinstance(name, str) for name in files):
        raise BagFormatError(f'{metadata_path}: relative_file_paths {files!r} is not a list of '
                             'file names')
    if len(files) != 1:
        raise BagError(f'{metadata_path}: a bag of {len(files)} files {files}; give one of the '
                       '.mcap files (split bags are not merged)')
    return files[0]
