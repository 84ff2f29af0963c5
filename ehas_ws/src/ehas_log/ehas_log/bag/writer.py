"""MCAP writer in rosbag2's ros2 profile (what ``ros2 bag record -s mcap`` writes on Jazzy).

Layout: header (profile ``ros2``), one ``ros2msg`` schema per message type holding the full
concatenated definition, one ``cdr`` channel per topic with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, messages in chunks (zstd, lz4 or none), the ``ehas`` metadata record
with the run's settings right after the header, and at close the ``rosbag2`` metadata record
(``serialized_metadata``), then the summary and indexes.

Crash safety: every completed chunk goes straight to the OS with ``write(2)`` (the stream is not
buffered in the process), so after SIGKILL all messages of completed chunks are on disk;
``BagReader(path, recover=True)`` reads them back and ``scripts/repair`` rewrites them into a
finalised file. With ``max_chunk_duration_ns`` a chunk never spans more log time than that, which
bounds the loss to that much data whatever the message rate.
"""
import json
import operator
import os
import threading
from importlib.metadata import PackageNotFoundError, version

from mcap import __version__ as mcap_version
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
import yaml

from . import msgdefs, qos, rosbag2
from .cdr import UnsupportedType, serialized_size
from .errors import BagError

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
ROSBAG2_METADATA_NAME = 'rosbag2'
EHAS_METADATA_NAME = 'ehas'
ROSBAG2_METADATA_VERSION = 9
# libmcap's default (rosbag2 uses it unless a storage preset says otherwise).
DEFAULT_CHUNK_SIZE = 768 * 1024
MIN_CHUNK_SIZE = 1024
MAX_CHUNK_SIZE = 1 << 30
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}


def software_version():
    """Return the installed ehas_log version (``0+unknown`` if not installed)."""
    try:
        return version('ehas_log')
    except PackageNotFoundError:
        return '0+unknown'


LIBRARY = f'ehas_log/{software_version()}; mcap-python/{mcap_version}'


def encode_metadata_value(value):
    """MCAP metadata values are strings: strings are kept, anything else becomes JSON."""
    if isinstance(value, str):
        return value
    try:
        return json.dumps(value, sort_keys=True, allow_nan=True, default=_json_default)
    except (TypeError, ValueError) as error:
        raise BagError(f'metadata value {value!r} cannot be stored as JSON ({error})') from error


def trimmed_serialization(message):
    """``serialize_message`` cut to the exact CDR length (see :mod:`.cdr`), as DDS sends it."""
    data = serialize_message(message)
    try:
        size = serialized_size(message)
    except UnsupportedType:
        return data
    return data[:size] if size < len(data) else data


def _json_default(value):
    if hasattr(value, 'tolist'):
        return value.tolist()
    if hasattr(value, '__dataclass_fields__'):
        return {name: getattr(value, name) for name in value.__dataclass_fields__}
    raise TypeError(f'{type(value).__name__} is not JSON serialisable')


class _UnbufferedFile:
    """File whose every write reaches the OS at once, so a killed process loses no chunk.

    ``written`` counts the bytes written, so the caller sees when the mcap writer completed a
    chunk without a system call.
    """

    def __init__(self, path):
        # 'xb': the existence check and the creation are one step, so a file that appeared
        # meanwhile is never truncated.
        self._file = open(path, 'xb', buffering=0)
        self.written = 0

    def write(self, data):
        view = memoryview(data)
        while view:
            written = self._file.write(view)
            view = view[written:]
        self.written += len(data)
        return len(data)

    def tell(self):
        return self._file.tell()

    def flush(self):
        pass

    def fsync(self):
        os.fsync(self._file.fileno())

    def close(self):
        self._file.close()


class _Topic:
    __slots__ = ('name', 'type_name', 'channel_id', 'message_class', 'qos_yaml', 'type_hash',
                 'count')

    def __init__(self, name, type_name, channel_id, qos_yaml, type_hash):
        self.name = name
        self.type_name = type_name
        self.channel_id = channel_id
        self.message_class = None
        self.qos_yaml = qos_yaml
        self.type_hash = type_hash
        self.count = 0


def absolute_topic(topic):
    """rosbag2 stores fully qualified names: a relative contract name gets a leading ``/``."""
    if not isinstance(topic, str) or not topic.strip('/'):
        raise BagError(f'topic {topic!r} is not a ROS topic name')
    return topic if topic.startswith('/') else '/' + topic


class BagWriter:
    """Write an MCAP file in the ros2 profile.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mcap`` file, or with ``directory`` the rosbag2 bag directory to create. Its
        parent directory must exist.
    metadata : dict, optional
        The run's settings (gains, X0, scenario, seed, ...), stored as the ``ehas`` metadata
        record; non-string values are JSON-encoded. ``software_version`` is added if absent.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size in bytes at which a chunk is completed and written (B).
    overwrite : bool
        Replace an existing file instead of raising.
    max_chunk_duration_ns : int, optional
        Complete the open chunk before a message whose log time is this far (ns) or further
        from the chunk's first message, so no chunk spans more log time: a process killed with
        SIGKILL loses less than this much data. None: chunks are completed by size only.
    final_name : str, optional
        File name the embedded rosbag2 metadata gives (``relative_file_paths``, ``files``) when
        the file is written under a temporary name and renamed afterwards; default the base
        name of ``path``. Not with ``directory``.
    directory : bool
        Write a rosbag2 bag directory (what ``ros2 bag record -s mcap`` writes): ``path`` is
        created (it must not exist) and holds ``<name>_0.mcap`` and, once closed,
        ``metadata.yaml``. :attr:`path` is then the ``.mcap`` file, :attr:`bag_directory`
        the directory.

    Examples
    --------
    >>> with BagWriter('run.mcap', {'seed': 1}) as bag:            # doctest: +SKIP
    ...     bag.add_topic('/actuator/state', 'sensor_msgs/msg/JointState')
    ...     bag.write('/actuator/state', msg, log_time_ns=1_000_000)
    """

    def __init__(self, path, metadata=None, compression='zstd', chunk_size=DEFAULT_CHUNK_SIZE,
                 overwrite=False, max_chunk_duration_ns=None, final_name=None,
                 directory=False):
        self.bag_directory = os.fspath(path) if directory else None
        self.path = (os.path.join(self.bag_directory, rosbag2.storage_file_name(path))
                     if directory else os.fspath(path))
        if directory and (final_name is not None or overwrite):
            raise BagError('final_name and overwrite are for a bare .mcap file; a bag '
                           'directory is always new and names its file itself')
        if final_name is not None and (not isinstance(final_name, str) or not final_name
                                       or os.path.basename(final_name) != final_name):
            raise BagError(f'final_name {final_name!r} is not allowed; use a file name without '
                           'a directory')
        self.final_name = final_name or os.path.basename(self.path)
        if compression not in COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not supported; allowed: '
                           f'{sorted(COMPRESSIONS)}')
        if (not isinstance(chunk_size, int) or isinstance(chunk_size, bool)
                or not MIN_CHUNK_SIZE <= chunk_size <= MAX_CHUNK_SIZE):
            raise BagError(f'chunk_size {chunk_size!r} is out of range; allowed: integer bytes '
                           f'in [{MIN_CHUNK_SIZE}, {MAX_CHUNK_SIZE}]')
        if metadata is not None and not isinstance(metadata, dict):
            raise BagError(f'metadata {metadata!r} must be a dict of settings')
        if max_chunk_duration_ns is not None and (
                isinstance(max_chunk_duration_ns, bool)
                or not isinstance(max_chunk_duration_ns, int) or max_chunk_duration_ns <= 0):
            raise BagError(f'max_chunk_duration_ns {max_chunk_duration_ns!r} is not allowed; '
                           'use a positive integer number of nanoseconds or None')
        settings = dict(metadata or {})
        settings.setdefault('software_version', software_version())
        encoded_settings = {str(key): encode_metadata_value(value)
                            for key, value in settings.items()}
        if directory:
            rosbag2.create_directory(self.bag_directory)
        else:
            parent = os.path.dirname(os.path.abspath(self.path))
            if not os.path.isdir(parent):
                raise BagError(f'output directory {parent!r} does not exist')
        if overwrite and os.path.isfile(self.path):
            os.unlink(self.path)
        try:
            self._stream = _UnbufferedFile(self.path)
        except OSError as error:
            self._remove_bag_directory()
            if isinstance(error, FileExistsError):
                raise BagError(f'output {self.path!r} already exists; choose another path or '
                               'pass overwrite=True') from None
            raise BagError(f'output {self.path!r} cannot be created ({error.strerror}); choose '
                           'a writable path') from None
        self.compression = compression
        self.chunk_size = chunk_size
        self.max_chunk_duration_ns = max_chunk_duration_ns
        self._lock = threading.Lock()
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=COMPRESSIONS[compression])
        self._schemas = {}
        self._topics = {}
        self._first_log_time = None
        self._last_log_time = None
        self._chunk_first_log_time = None
        self._closed = False
        self.settings = settings
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._writer.add_metadata(EHAS_METADATA_NAME, encoded_settings)
        except OSError as error:
            self.discard()
            raise BagError(f'output {self.path!r} cannot be written ({error.strerror})') from None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        self.close()

    @property
    def closed(self):
        """True once :meth:`close` finalised the file."""
        return self._closed

    @property
    def topics(self):
        """Dict of topic name to three-part message type of the registered topics."""
        return {name: topic.type_name for name, topic in self._topics.items()}

    @property
    def message_counts(self):
        """Dict of topic name to messages written so far."""
        return {name: topic.count for name, topic in self._topics.items()}

    def _check_open(self):
        if self._closed:
            raise BagError(f'{self.path}: the writer is closed')

    def discard(self):
        """Close and delete the file: for a recording that failed before it held anything."""
        with self._lock:
            self._closed = True
            self._stream.close()
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass
            self._remove_bag_directory()

    def _remove_bag_directory(self):
        if self.bag_directory is not None:
            try:
                os.rmdir(self.bag_directory)
            except OSError:
                pass  # not empty: something else was put there, which stays

    def add_topic(self, topic, msg_type, qos_profiles=None):
        """Register a topic (a channel) and, once per type, its schema.

        Parameters
        ----------
        topic : str
            Topic name; a relative name is stored as ``/name``.
        msg_type : str
            ``pkg/msg/Name`` or ``pkg/Name``.
        qos_profiles : QoSProfile or sequence of QoSProfile or str, optional
            The publishers' offered profiles (one per publisher), or an ``offered_qos_profiles``
            YAML string. None stores an empty string, as rosbag2 does without offers.

        Returns
        -------
        str
            The stored (absolute) topic name.
        """
        name = absolute_topic(topic)
        type_name = msgdefs.normalize_type(msg_type)
        if isinstance(qos_profiles, QoSProfile):
            qos_profiles = [qos_profiles]
        if qos_profiles is None:
            qos_yaml = ''
        elif isinstance(qos_profiles, str):
            qos.profiles_from_yaml(qos_profiles, where=f'topic {name} qos_profiles')
            qos_yaml = qos_profiles
        else:
            profiles = list(qos_profiles)
            if not all(isinstance(p, QoSProfile) for p in profiles):
                raise BagError(f'topic {name}: qos_profiles {qos_profiles!r} must be QoSProfile '
                               'objects or a YAML string')
            qos_yaml = qos.profiles_to_yaml(profiles)
        definition = None if type_name in self._schemas else msgdefs.message_definition(type_name)
        return self._register(name, type_name, SCHEMA_ENCODING,
                              definition.encode('utf-8') if definition is not None else b'',
                              MESSAGE_ENCODING, qos_yaml, msgdefs.type_hash(type_name))

    def add_recorded_topic(self, topic, schema_name, schema_encoding, schema_data,
                           message_encoding, channel_metadata):
        """Register a topic with the schema and channel records of another file, as they are.

        For rewriting a log (``scripts/repair``): the schema text is kept even when the type is
        not installed here, and the channel keeps its ``offered_qos_profiles`` and
        ``topic_type_hash``.

        Parameters
        ----------
        topic : str
            Topic name (stored absolute).
        schema_name, schema_encoding : str
            The schema's name (``pkg/msg/Name``) and encoding (``ros2msg``).
        schema_data : bytes
            The schema's definition text.
        message_encoding : str
            The channel's message encoding (``cdr``).
        channel_metadata : dict of str
            The channel's metadata.

        Returns
        -------
        str
            The stored (absolute) topic name.
        """
        metadata = {str(key): str(value) for key, value in dict(channel_metadata).items()}
        qos_yaml = metadata.get('offered_qos_profiles', '')
        return self._register(absolute_topic(topic), schema_name, schema_encoding,
                              bytes(schema_data), message_encoding, qos_yaml,
                              metadata.get('topic_type_hash', ''), metadata)

    def _register(self, name, type_name, schema_encoding, schema_data, message_encoding,
                  qos_yaml, type_hash, channel_metadata=None):
        with self._lock:
            self._check_open()
            if name in self._topics:
                existing = self._topics[name]
                if existing.type_name != type_name:
                    raise BagError(f'topic {name} is already registered with type '
                                   f'{existing.type_name}, not {type_name}')
                return name
            records = RecordBuilder()
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=type_name, encoding=schema_encoding, data=schema_data)
                self._schemas[type_name] = schema_id
                Schema(id=schema_id, name=type_name, encoding=schema_encoding,
                       data=schema_data).write(records)
            if channel_metadata is None:
                channel_metadata = {'offered_qos_profiles': qos_yaml,
                                    'topic_type_hash': type_hash}
            channel_id = self._writer.register_channel(
                topic=name, message_encoding=message_encoding, schema_id=schema_id,
                metadata=channel_metadata)
            Channel(id=channel_id, topic=name, message_encoding=message_encoding,
                    schema_id=schema_id, metadata=channel_metadata).write(records)
            # The mcap writer puts these records only into the chunk with the next messages;
            # repeated outside chunks at once, they survive the loss of that chunk, so an
            # unfinished file (no summary) still names the channel of every later message.
            self._stream.write(records.end())
            self._topics[name] = _Topic(name, type_name, channel_id, qos_yaml, type_hash)
        return name

    def write(self, topic, message, log_time_ns, publish_time_ns=None, sequence=0):
        """Append one message.

        Parameters
        ----------
        topic : str
            A registered topic.
        message : ROS message or bytes
            A message of the topic's type (serialised with ``rclpy.serialization``) or its CDR
            bytes.
        log_time_ns : int
            Receive (log) time, ns since the epoch of the recording clock.
        publish_time_ns : int, optional
            Publish time in ns; defaults to ``log_time_ns``.
        sequence : int
            Publisher sequence number (uint32, wraps).
        """
        name = absolute_topic(topic)
        entry = self._topics.get(name)
        if entry is None:
            raise BagError(f'{self.path}: topic {name} is not registered; call add_topic first '
                           f'(registered: {sorted(self._topics)})')
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            if entry.message_class is None:
                entry.message_class = msgdefs.message_class(entry.type_name)
            if not isinstance(message, entry.message_class):
                raise BagError(f'topic {name} has type {entry.type_name}; got a '
                               f'{type(message).__module__}.{type(message).__name__}')
            data = trimmed_serialization(message)
        log_time = self._check_time(log_time_ns, 'log_time_ns')
        publish_time = log_time if publish_time_ns is None else self._check_time(
            publish_time_ns, 'publish_time_ns')
        with self._lock:
            self._check_open()
            first = self._chunk_first_log_time
            if first is not None and abs(log_time - first) >= (self.max_chunk_duration_ns
                                                                or 1 << 64):
                self._writer.flush()
                first = None
            before = self._stream.written
            self._writer.add_message(channel_id=entry.channel_id, log_time=log_time, data=data,
                                     publish_time=publish_time,
                                     sequence=int(sequence) & 0xFFFFFFFF)
            # The size limit completes a chunk right after the message that filled it.
            self._chunk_first_log_time = (None if self._stream.written != before
                                          else log_time if first is None else first)
            entry.count += 1
            if self._first_log_time is None or log_time < self._first_log_time:
                self._first_log_time = log_time
            if self._last_log_time is None or log_time > self._last_log_time:
                self._last_log_time = log_time

    @staticmethod
    def _check_time(value, what):
        try:
            if isinstance(value, bool):
                raise TypeError
            value = operator.index(value)
        except TypeError:
            raise BagError(f'{what} {value!r} must be an integer number of nanoseconds') from None
        if not 0 <= value < 1 << 64:
            raise BagError(f'{what} {value} is out of range; allowed: [0, 2**64) ns')
        return value

    def add_metadata(self, name, values):
        """Add a metadata record (``name`` -> dict of strings; non-strings are JSON-encoded)."""
        if not isinstance(name, str) or not name or name == ROSBAG2_METADATA_NAME:
            raise BagError(f'metadata name {name!r} is not allowed; use a non-empty name other '
                           f'than {ROSBAG2_METADATA_NAME!r} (written at close)')
        if not isinstance(values, dict):
            raise BagError(f'metadata {name!r}: values {values!r} must be a dict')
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, {str(k): encode_metadata_value(v)
                                             for k, v in values.items()})

    def flush(self, fsync=False):
        """Complete the open chunk now and hand it to the OS (``fsync`` also syncs the disk)."""
        with self._lock:
            self._check_open()
            self._writer.flush()
            self._chunk_first_log_time = None
            if fsync:
                self._stream.fsync()

    def _rosbag2_metadata(self):
        start = self._first_log_time or 0
        duration = (self._last_log_time - start) if self._last_log_time is not None else 0
        count = sum(topic.count for topic in self._topics.values())
        file_name = self.final_name
        topics = []
        for topic in self._topics.values():
            topics.append({
                'topic_metadata': {
                    'name': topic.name,
                    'type': topic.type_name,
                    'serialization_format': MESSAGE_ENCODING,
                    'offered_qos_profiles': yaml.safe_load(topic.qos_yaml) or [],
                    'type_description_hash': topic.type_hash,
                },
                'message_count': topic.count,
            })
        metadata = {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': None,
            'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
        }
        return yaml.safe_dump(metadata, sort_keys=False, default_flow_style=False)

    def close(self):
        """Finalise the file: rosbag2 metadata record, summary, indexes, footer. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            serialized = self._rosbag2_metadata()
            try:
                self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                          {'serialized_metadata': serialized})
                self._writer.finish()
            finally:
                self._stream.close()
            if self.bag_directory is not None:
                rosbag2.write_metadata_file(self.bag_directory, serialized)
