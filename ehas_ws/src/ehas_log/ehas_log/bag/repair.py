"""Rewrite a killed, truncated or partly damaged MCAP log into a finalised, indexed file.

Usage: ``scripts/repair IN OUT [--compression zstd|lz4|none] [--chunk-size BYTES]``

``IN`` is an .mcap file or a rosbag2 bag directory (a killed recording's has no
``metadata.yaml``); ``OUT`` is a new bag directory, or a bare file if it ends in ``.mcap``.

A recording killed with SIGKILL (or a copy cut off) has no summary, statistics, chunk indexes or
footer, so only streaming readers open it; rosbags, mcap's indexed reader, Foxglove and
PlotJuggler need the indexed file this tool writes. Every intact message is copied in file order
with its times, sequence number, channel metadata (QoS offers, type hash) and schema text; damaged
chunks (CRC, zstd or lz4 errors) and messages whose channel record was lost are skipped and
counted; reading stops at the cut of a truncated file (or resumes at the next indexed chunk of a
finalised one). The ``ehas`` settings and other metadata records are copied, the ``rosbag2``
record is written anew for the output file (its name, counts, duration), and an ``ehas_repair``
record states the source and what was skipped.
"""
import argparse
import os
import sys
from dataclasses import dataclass

from .cli import chunk_size_argument
from .errors import BagError
from .reader import BagReader
from .writer import (COMPRESSIONS, DEFAULT_CHUNK_SIZE, EHAS_METADATA_NAME, ROSBAG2_METADATA_NAME,
                     BagWriter)

REPAIR_METADATA_NAME = 'ehas_repair'


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair` wrote and skipped."""

    messages: int
    topics: int
    skipped_chunks: int
    orphan_messages: int
    truncated_at: int
    input_size: int
    damage: tuple

    def text(self, output):
        """One-line summary for the command line."""
        skipped = [f'{self.skipped_chunks} damaged chunk(s) skipped',
                   f'{self.orphan_messages} message(s) without channel skipped']
        if self.truncated_at == self.input_size:
            skipped.append(f'input ends at byte {self.truncated_at} without a footer')
        elif self.truncated_at is not None:
            skipped.append(f'input unreadable from byte {self.truncated_at} on')
        state = '; '.join(skipped) if self.damage else 'no damage found'
        return f'wrote {self.messages} messages on {self.topics} topics to {output} ({state})'


def repair(source, output, compression=None, chunk_size=DEFAULT_CHUNK_SIZE):
    """Write every intact message of ``source`` into a new finalised file ``output``.

    Parameters
    ----------
    source : str or os.PathLike
        The damaged or unfinished ``.mcap`` file or bag directory (not modified).
    output : str or os.PathLike
        The new file (a name ending in ``.mcap``) or bag directory; must not exist (it is
        removed again if the repair fails).
    compression : {'zstd', 'lz4', 'none'}, optional
        Chunk compression of the output (default: the source's, else zstd).
    chunk_size : int
        Uncompressed chunk size of the output, B.

    Returns
    -------
    RepairReport

    Raises
    ------
    BagError
        The source is not MCAP or unreadable, or the output cannot be written.
    """
    source, output = os.fspath(source), os.fspath(output)
    if os.path.abspath(source) == os.path.abspath(output) or (
            os.path.exists(output) and os.path.samefile(source, output)):
        raise BagError(f'repair output {output!r} is the input; give a new file')
    reader = BagReader(source, recover=True)
    source = reader.path
    # A full read counts the damaged chunks and lost channels even of a finalised file.
    reader.verify()
    if compression is None:
        found = [name for name in reader.compression if name in COMPRESSIONS]
        compression = found[0] if found else 'zstd'
    metadata = reader.metadata
    writer = BagWriter(output, metadata.get(EHAS_METADATA_NAME, {}), compression=compression,
                       chunk_size=chunk_size, directory=not output.endswith('.mcap'))
    try:
        for name, values in metadata.items():
            if name not in (EHAS_METADATA_NAME, ROSBAG2_METADATA_NAME):
                writer.add_metadata(name, values)
        for channel, schema in reader.channel_records:
            writer.add_recorded_topic(
                channel.topic, schema.name if schema else '', schema.encoding if schema else '',
                schema.data if schema else b'', channel.message_encoding, channel.metadata)
        for message in reader.messages(decoder=None):
            writer.write(message.topic, message.data, message.log_time_ns,
                         publish_time_ns=message.publish_time_ns, sequence=message.sequence)
        report = RepairReport(
            messages=sum(writer.message_counts.values()), topics=len(writer.topics),
            skipped_chunks=reader.skipped_chunks, orphan_messages=reader.orphan_messages,
            truncated_at=None if reader.finalised and not reader.damage else reader.truncated_at,
            input_size=os.path.getsize(source), damage=tuple(reader.damage))
        writer.add_metadata(REPAIR_METADATA_NAME, {
            'source': os.path.basename(source), 'messages': report.messages,
            'skipped_chunks': report.skipped_chunks, 'orphan_messages': report.orphan_messages,
            'damage': list(report.damage)})
    except BaseException:
        writer.discard()
        raise
    writer.close()
    return report


def main(argv=None):
    """Entry point of ``scripts/repair``; returns the exit code (2 if nothing was written)."""
    parser = argparse.ArgumentParser(prog='repair', description=__doc__.splitlines()[0])
    parser.add_argument('input', help='damaged or unfinished .mcap file or bag directory (left '
                        'as it is)')
    parser.add_argument('output', help='new bag directory, or .mcap file if the name ends in '
                        '.mcap (must not exist)')
    parser.add_argument('--compression', choices=sorted(COMPRESSIONS),
                        help="chunk compression of the output (default: the input's)")
    parser.add_argument('--chunk-size', type=chunk_size_argument, default=DEFAULT_CHUNK_SIZE,
                        help=f'chunk size in bytes (default {DEFAULT_CHUNK_SIZE})')
    args = parser.parse_args(argv)
    try:
        report = repair(args.input, args.output, args.compression, args.chunk_size)
    except BagError as error:
        print(f'repair: {error}', file=sys.stderr)
        return 2
    for problem in report.damage:
        print(f'repair: {args.input}: {problem}', file=sys.stderr)
    print(f'repair: {report.text(args.output)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
