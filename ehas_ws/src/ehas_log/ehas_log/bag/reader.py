"""MCAP reader: structure, messages, two decoders, and recovery of damaged files.

Opening a finalised file takes its structure (schemas, channels, counts, times, chunks,
metadata) from the summary section without touching the data. A file without a usable summary
(truncated: the recording was killed) is scanned linearly instead. Messages are always read
linearly (``mcap.stream_reader.StreamReader``) record by record, chunks decompressed and
CRC-checked one at a time, so

* a truncated file yields every message of the chunks before the cut;
* a chunk whose data is corrupted (CRC or decompression failure) is skipped and reading goes on
  with the next record;
* corruption of the record framing itself stops reading at that byte.

Without ``recover=True`` any damage raises :class:`BagDamagedError` naming the file, the byte
offset, the problem and how many messages are recoverable (at open for a truncated file, while
iterating for a corrupted chunk; :meth:`BagReader.verify` checks a whole file up front).
Messages come in file order, which is log-time order for files from
:class:`~ehas_log.bag.writer.BagWriter` with a monotonic clock; ``log_time_order=True``
sorts them (stable) in memory.
"""
import json
import os
import stat
import struct
import zlib
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from rclpy.serialization import deserialize_message
from zstandard import ZstdError

from . import msgdefs, rosbag2
from .errors import BagDamagedError, BagError, BagFormatError, BagSchemaError, BagTopicError
from .writer import EHAS_METADATA_NAME, MESSAGE_ENCODING, ROSBAG2_METADATA_NAME, absolute_topic

MCAP_MAGIC = b'\x89MCAP0\r\n'
DECODERS = ('rclpy', 'mcap_ros2', None)
#: The refusals of a damaged file name the repair too: --recover only reads past the damage in
#: these tools, while a repaired file opens in Foxglove, PlotJuggler and ros2 bag as well.
REPAIR_HINT = ('rewrite it into a finalised file other tools open with scripts/repair IN OUT '
               '(ehas_log.bag.repair)')
# Errors the mcap record parsers raise on damaged bytes (short reads, garbage lengths or text)
# and the decompressors on damaged chunk data (lz4 raises RuntimeError).
DAMAGE_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, IndexError,
                 OverflowError, MemoryError, zlib.error, RuntimeError, ZstdError)


@dataclass(frozen=True)
class TopicInfo:
    """One channel of the file."""

    name: str
    type: str
    message_encoding: str
    schema_encoding: str
    message_count: int
    offered_qos_profiles: str
    type_hash: str


@dataclass(frozen=True)
class BagMessage:
    """One message: topic, type, times (ns), CDR bytes and, if a decoder was chosen, the object."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    message: object = None


@dataclass
class _Scan:
    header: Header = None
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    footer_found: bool = False
    compressions: set = field(default_factory=set)
    chunk_count: int = 0
    bad_chunks: int = 0
    orphan_messages: int = 0
    message_count: int = 0
    start_time_ns: int = None
    end_time_ns: int = None
    damage: list = field(default_factory=list)
    stopped_at: int = None


class _PositionFile:
    """Binary file that knows the offset of the record being parsed (for error messages)."""

    def __init__(self, path):
        self._file = open(path, 'rb')
        self.size = os.fstat(self._file.fileno()).st_size

    def read(self, length=-1):
        return self._file.read(length)

    def tell(self):
        return self._file.tell()

    def seek(self, offset):
        self._file.seek(offset)

    def close(self):
        self._file.close()


def log_file(path):
    """The MCAP file of a log given as a file or as a rosbag2 bag directory.

    Raises
    ------
    BagError
        ``path`` does not exist, is not a regular file or bag directory, or the directory
        is not one MCAP bag (see :func:`rosbag2.storage_file`).
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = rosbag2.storage_file(path)
    check_regular_file(path)
    return path


def check_regular_file(path):
    """Raise :class:`BagError` unless ``path`` is an existing regular file.

    Opening a FIFO or a character device would block or read forever instead of failing.
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise BagError(f'{path}: file does not exist') from None
    except OSError as error:
        raise BagError(f'{path}: cannot be read ({error.strerror})') from None
    if not stat.S_ISREG(mode):
        raise BagFormatError(f'{path}: not a regular file (a FIFO, socket or device); an MCAP '
                             'log must be a regular file')


def _check_magic(path):
    try:
        with open(path, 'rb') as stream:
            magic = stream.read(MAGIC_SIZE)
    except OSError as error:
        raise BagError(f'{path}: cannot be read ({error.strerror})') from None
    if magic != MCAP_MAGIC:
        raise BagFormatError(f'{path}: not an MCAP file (starts with {magic[:8]!r}, expected '
                             f'the MCAP magic {MCAP_MAGIC!r})')


def _iterate(path, scan, on_damage, summary=None):
    """Yield ``(schema, channel, message)`` for every readable message, filling ``scan``.

    Each problem found is appended to ``scan.damage`` and passed to ``on_damage(text)``, which
    may raise to stop reading. With the file's ``summary``, reading resumes at the next indexed
    chunk after corrupted record framing, and messages missing against the summary's statistics
    are reported.
    """
    stream = _PositionFile(path)
    limit = max(stream.size, 1)
    resume_points = sorted(index.chunk_start_offset for index in summary.chunk_indexes) \
        if summary is not None else []
    if summary is not None:
        # Records before a damaged spot may be unreadable; the summary repeats them.
        scan.schemas.update(summary.schemas)
        scan.channels.update(summary.channels)
    records = StreamReader(stream, emit_chunks=True, record_size_limit=limit).records
    offset = 0
    try:
        while True:
            offset = stream.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except DAMAGE_ERRORS as error:
                truncated = offset >= stream.size or stream.tell() >= stream.size
                text = (f'{"truncated" if truncated else "corrupted"} at byte {offset} of '
                        f'{stream.size}: {type(error).__name__}: '
                        f'{str(error) or "unexpected end of data"}')
                following = [point for point in resume_points if point > offset]
                if following:
                    _damaged(scan, on_damage, f'{text}; resumed at the next chunk, byte '
                             f'{following[0]}')
                    stream.seek(following[0])
                    records = StreamReader(stream, skip_magic=True, emit_chunks=True,
                                           record_size_limit=limit).records
                    continue
                scan.stopped_at = offset
                _damaged(scan, on_damage, text)
                break
            if isinstance(record, Chunk):
                scan.chunk_count += 1
                scan.compressions.add(record.compression or 'none')
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except DAMAGE_ERRORS as error:
                    scan.bad_chunks += 1
                    _damaged(scan, on_damage, f'chunk at byte {offset} skipped '
                             f'({type(error).__name__}: {error})')
                    continue
            else:
                inner = (record,)
            for item in inner:
                message = _handle(item, scan, offset, on_damage)
                if message is not None:
                    yield message
    finally:
        stream.close()
    if not scan.footer_found and scan.stopped_at is None:
        scan.stopped_at = stream.size
        _damaged(scan, on_damage, f'no footer: truncated at byte {stream.size}')
    if summary is not None and summary.statistics is not None and (
            scan.message_count < summary.statistics.message_count) and not scan.damage:
        _damaged(scan, on_damage, f'{summary.statistics.message_count - scan.message_count} of '
                 f'{summary.statistics.message_count} messages in the summary were not found '
                 '(unreadable records skipped)')


def _damaged(scan, on_damage, text):
    scan.damage.append(text)
    on_damage(text)


def _handle(record, scan, offset, on_damage):
    if isinstance(record, Message):
        channel = scan.channels.get(record.channel_id)
        if channel is None:
            scan.orphan_messages += 1
            _damaged(scan, on_damage, f'message at byte {offset} names unknown channel '
                     f'{record.channel_id}; skipped')
            return None
        scan.message_count += 1
        scan.counts[channel.topic] = scan.counts.get(channel.topic, 0) + 1
        if scan.start_time_ns is None or record.log_time < scan.start_time_ns:
            scan.start_time_ns = record.log_time
        if scan.end_time_ns is None or record.log_time > scan.end_time_ns:
            scan.end_time_ns = record.log_time
        return scan.schemas.get(channel.schema_id), channel, record
    if isinstance(record, Schema):
        scan.schemas[record.id] = record
    elif isinstance(record, Channel):
        scan.channels.setdefault(record.id, record)
    elif isinstance(record, Header):
        scan.header = record
    elif isinstance(record, Metadata):
        scan.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, Footer):
        scan.footer_found = True
    return None


def _read_summary(path):
    """``(header, summary, metadata)`` of a finalised file, or None if it has no usable summary."""
    try:
        with open(path, 'rb') as stream:
            reader = SeekingReader(stream, record_size_limit=os.path.getsize(path))
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    except DAMAGE_ERRORS:
        return None
    if any(channel_id not in summary.channels
           for channel_id in summary.statistics.channel_message_counts):
        return None
    return header, summary, metadata


def _summary_scan(header, summary, metadata):
    """Structure of a finalised file from its summary section."""
    statistics = summary.statistics
    scan = _Scan(header=header, schemas=dict(summary.schemas), channels=dict(summary.channels),
                 metadata=metadata, footer_found=True)
    for channel_id, count in statistics.channel_message_counts.items():
        topic = scan.channels[channel_id].topic
        scan.counts[topic] = scan.counts.get(topic, 0) + count
    scan.message_count = statistics.message_count
    if statistics.message_count:
        scan.start_time_ns = statistics.message_start_time
        scan.end_time_ns = statistics.message_end_time
    scan.chunk_count = len(summary.chunk_indexes)
    scan.compressions = {index.compression or 'none' for index in summary.chunk_indexes}
    return scan


def _ignore(text):
    pass


def decode_setting(text):
    """Inverse of the writer's metadata encoding: JSON if it parses, else the string itself."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


class BagReader:
    """Read an MCAP log written by :class:`BagWriter`, ``ros2 bag record`` or any ros2-profile tool.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file or a rosbag2 bag directory holding one (``metadata.yaml`` and
        ``<name>_0.mcap``, or only the ``.mcap`` of a recording killed before it finished).
        :attr:`path` is the ``.mcap`` file, :attr:`source` what was given.
    recover : bool
        Accept a damaged file and read what can be read (see the module docstring); the damage is
        listed in :attr:`damage`. Without it damage raises :class:`BagDamagedError`.

    Raises
    ------
    BagFormatError
        Not an MCAP file.
    BagDamagedError
        Truncated or corrupted and ``recover`` is False.
    """

    def __init__(self, path, recover=False):
        self.source = os.fspath(path)
        self.path = log_file(self.source)
        self._recover = bool(recover)
        self._decoders = {}
        _check_magic(self.path)
        found = _read_summary(self.path)
        self._summary = found[1] if found is not None else None
        self._scan = _summary_scan(*found) if found is not None else self._full_scan()

    def _full_scan(self):
        scan = _Scan()
        for _ in _iterate(self.path, scan, _ignore, self._summary):
            pass
        if scan.damage and not self._recover:
            self._raise_damaged(scan.damage, scan.message_count, scan.chunk_count - scan.bad_chunks)
        return scan

    def _raise_damaged(self, damage, messages, chunks):
        raise BagDamagedError(
            f'{self.path}: {"; ".join(damage[:3])}{" ..." if len(damage) > 3 else ""}. '
            f'{messages} messages in {chunks} intact chunks are recoverable: open with '
            f"BagReader(path, recover=True) or the tools' --recover option, or {REPAIR_HINT}",
            messages)

    def verify(self):
        """Read the whole file now; return the damage list (empty if intact).

        Replaces the summary's figures by what was actually read. Raises
        :class:`BagDamagedError` on damage unless the reader was opened with ``recover=True``.
        """
        self._scan = self._full_scan()
        return self.damage

    @property
    def damage(self):
        """List of damage descriptions (empty for an intact, finalised file)."""
        return list(self._scan.damage)

    @property
    def finalised(self):
        """True if the file has its footer (closed by the writer, not killed)."""
        return self._scan.footer_found

    @property
    def profile(self):
        """Header profile (``ros2`` for rosbag2 files)."""
        return self._scan.header.profile if self._scan.header else ''

    @property
    def library(self):
        """Header library string of the writer."""
        return self._scan.header.library if self._scan.header else ''

    @property
    def topics(self):
        """Dict of topic name to :class:`TopicInfo`, in channel order."""
        topics = {}
        for channel in self._scan.channels.values():
            schema = self._scan.schemas.get(channel.schema_id)
            topics[channel.topic] = TopicInfo(
                name=channel.topic,
                type=schema.name if schema else '',
                message_encoding=channel.message_encoding,
                schema_encoding=schema.encoding if schema else '',
                message_count=self._scan.counts.get(channel.topic, 0),
                offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
                type_hash=channel.metadata.get('topic_type_hash', ''))
        return topics

    @property
    def metadata(self):
        """Dict of metadata record name to its dict of strings."""
        return {name: dict(values) for name, values in self._scan.metadata.items()}

    @property
    def settings(self):
        """The run's settings (``ehas`` record), JSON values decoded; empty if absent."""
        return {key: decode_setting(value)
                for key, value in self._scan.metadata.get(EHAS_METADATA_NAME, {}).items()}

    @property
    def message_counts(self):
        """Dict of topic name to message count (the summary's, or what a scan found)."""
        return dict(self._scan.counts)

    @property
    def rosbag2_metadata(self):
        """rosbag2's ``serialized_metadata`` YAML text ('' if absent)."""
        return self._scan.metadata.get(ROSBAG2_METADATA_NAME, {}).get('serialized_metadata', '')

    @property
    def message_count(self):
        """Messages readable from the file."""
        return self._scan.message_count

    @property
    def start_time_ns(self):
        """Earliest log time (ns), None without messages."""
        return self._scan.start_time_ns

    @property
    def end_time_ns(self):
        """Latest log time (ns), None without messages."""
        return self._scan.end_time_ns

    @property
    def duration_ns(self):
        """End minus start log time (ns), 0 without messages."""
        if self._scan.start_time_ns is None:
            return 0
        return self._scan.end_time_ns - self._scan.start_time_ns

    @property
    def compression(self):
        """Chunk compressions found (sorted list, e.g. ``['zstd']``)."""
        return sorted(self._scan.compressions)

    @property
    def chunk_count(self):
        """Chunks found (including skipped damaged ones)."""
        return self._scan.chunk_count

    @property
    def skipped_chunks(self):
        """Chunks whose data was damaged (CRC or decompression) and skipped by the last full read.

        Counted at open for a file without a usable summary, by :meth:`verify`, and by every
        completed :meth:`messages` pass.
        """
        return self._scan.bad_chunks

    @property
    def orphan_messages(self):
        """Messages skipped by the last full read because their channel record was lost."""
        return self._scan.orphan_messages

    @property
    def truncated_at(self):
        """Byte offset where reading stopped (damage, or the end of an unfinished file), or None."""
        return self._scan.stopped_at

    @property
    def channel_records(self):
        """List of ``(channel, schema)`` mcap records (schema None if unknown), channel order.

        For tools that rewrite a file with its original channel metadata and schema text.
        """
        return [(channel, self._scan.schemas.get(channel.schema_id))
                for channel in self._scan.channels.values()]

    def resolve_topics(self, topics):
        """Return the stored names of ``topics`` (relative names get ``/``); raise if missing."""
        if topics is None:
            return None
        if isinstance(topics, str):
            topics = [topics]
        available = {channel.topic for channel in self._scan.channels.values()}
        resolved = [absolute_topic(t) for t in topics]
        missing = [t for t in resolved if t not in available]
        if missing:
            raise BagTopicError(f'{self.path}: topic(s) {missing} not in the file; available: '
                                f'{sorted(available)}')
        return set(resolved)

    def _decoder_for(self, schema, channel, decoder):
        if decoder is None:
            return None
        key = (decoder, channel.id)
        if key in self._decoders:
            return self._decoders[key]
        if channel.message_encoding != MESSAGE_ENCODING:
            raise BagFormatError(f'{self.path}: topic {channel.topic} has message encoding '
                                 f'{channel.message_encoding!r}; only {MESSAGE_ENCODING!r} decodes')
        if schema is None:
            raise BagSchemaError(f'{self.path}: topic {channel.topic} has no schema')
        if decoder == 'rclpy':
            message_class = msgdefs.message_class(schema.name)
            function = lambda data: deserialize_message(data, message_class)  # noqa: E731
        else:
            from mcap_ros2.decoder import DecoderFactory
            try:
                function = DecoderFactory().decoder_for(MESSAGE_ENCODING, schema)
            except Exception as error:
                raise BagSchemaError(f'{self.path}: schema {schema.name!r} of topic '
                                     f'{channel.topic} does not parse ({error})') from error
            if function is None:
                raise BagSchemaError(f'{self.path}: schema {schema.name!r} of topic '
                                     f'{channel.topic} has encoding {schema.encoding!r}; '
                                     "mcap_ros2 decodes only 'ros2msg'")
        self._decoders[key] = function
        return function

    def messages(self, topics=None, start_time_ns=None, end_time_ns=None, decoder='rclpy',
                 log_time_order=False):
        """Iterate the messages.

        Parameters
        ----------
        topics : str or sequence of str, optional
            Topics to read (all if None). A topic not in the file raises :class:`BagTopicError`.
        start_time_ns, end_time_ns : int, optional
            Keep log times in ``[start_time_ns, end_time_ns)`` (ns).
        decoder : {'rclpy', 'mcap_ros2', None}
            ``'rclpy'`` deserialises into the installed generated class (type from the schema
            name); ``'mcap_ros2'`` builds a decoder from the schema text alone (independent of
            the installed packages); None leaves only the CDR bytes.
        log_time_order : bool
            Sort by log time (loads the selected messages into memory).

        Yields
        ------
        BagMessage
        """
        if decoder not in DECODERS:
            raise BagError(f'decoder {decoder!r} is not supported; allowed: {list(DECODERS)}')
        selected = self.resolve_topics(topics)
        for channel in self._scan.channels.values():
            if selected is None or channel.topic in selected:
                self._decoder_for(self._scan.schemas.get(channel.schema_id), channel, decoder)
        iterator = self._iter(selected, start_time_ns, end_time_ns, decoder)
        if log_time_order:
            iterator = iter(sorted(iterator, key=lambda m: m.log_time_ns))
        return iterator

    def _iter(self, selected, start_time_ns, end_time_ns, decoder):
        scan = _Scan()

        def on_damage(text):
            if text not in self._scan.damage:
                self._scan.damage.append(text)
            if not self._recover:
                raise BagDamagedError(
                    f'{self.path}: {text}. {scan.message_count} messages were read before the '
                    'damage; open with BagReader(path, recover=True) or the tools\' --recover '
                    f'option to skip the damaged parts, or {REPAIR_HINT}', scan.message_count)

        for schema, channel, record in _iterate(self.path, scan, on_damage, self._summary):
            if selected is not None and channel.topic not in selected:
                continue
            if start_time_ns is not None and record.log_time < start_time_ns:
                continue
            if end_time_ns is not None and record.log_time >= end_time_ns:
                continue
            function = self._decoder_for(schema, channel, decoder)
            decoded = None
            if function is not None:
                try:
                    decoded = function(record.data)
                except Exception as error:
                    raise BagSchemaError(
                        f'{self.path}: message on {channel.topic} at log time {record.log_time} '
                        f'ns does not decode as {schema.name} ({type(error).__name__}: '
                        f'{error})') from error
            yield BagMessage(topic=channel.topic, type=schema.name if schema else '',
                             log_time_ns=record.log_time, publish_time_ns=record.publish_time,
                             sequence=record.sequence, data=record.data, message=decoded)
        # Every pass reads every chunk (filters apply per message): its counts are the file's.
        self._scan.bad_chunks = scan.bad_chunks
        self._scan.orphan_messages = scan.orphan_messages
