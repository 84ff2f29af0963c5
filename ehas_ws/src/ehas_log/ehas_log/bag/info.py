"""Print what an MCAP log holds, like ``ros2 bag info``.

Usage: ``scripts/info LOG [LOG ...] [--recover]`` (.mcap files or rosbag2 bag directories): file
size, header profile and library,
duration, start and end, message count, chunk count and compression, per topic type, count and
QoS reliability/durability of the recorded publishers, and the metadata records (the run's
settings). A damaged file is reported with what can be recovered and how to repair it.
"""
import argparse
import datetime
import os
import sys

from . import qos
from .errors import BagError
from .reader import BagReader, decode_setting
from .writer import ROSBAG2_METADATA_NAME

_NS_PER_S = 1_000_000_000


def _time_text(nanoseconds):
    if nanoseconds is None:
        return '-'
    seconds = nanoseconds / _NS_PER_S
    # Logs of simulated time start near 0; an epoch date would be meaningless for them.
    if seconds < 365 * 24 * 3600:
        return f'{seconds:.9f} s'
    stamp = datetime.datetime.fromtimestamp(seconds, datetime.timezone.utc)
    return f'{stamp.isoformat()} ({seconds:.9f} s)'


def _qos_text(text):
    try:
        profiles = qos.profiles_from_yaml(text)
    except BagError:
        return 'unparsable'
    if not profiles:
        return '-'
    summary = sorted({f'{qos.profile_to_dict(p)["reliability"]}/'
                      f'{qos.profile_to_dict(p)["durability"]}' for p in profiles})
    return f'{len(profiles)} publisher(s) {", ".join(summary)}'


def describe(reader):
    """Return the info text of an open :class:`BagReader`."""
    lines = [f'Bag directory:     {reader.source}'] if reader.source != reader.path else []
    lines += [
        f'Files:             {reader.path}',
        f'Bag size:          {os.path.getsize(reader.path)} B',
        f'Storage id:        mcap (profile {reader.profile!r}, library {reader.library!r})',
        f'Duration:          {reader.duration_ns / _NS_PER_S:.9f} s',
        f'Start:             {_time_text(reader.start_time_ns)}',
        f'End:               {_time_text(reader.end_time_ns)}',
        f'Messages:          {reader.message_count}',
        f'Chunks:            {reader.chunk_count} ({", ".join(reader.compression) or "none"})',
        f'Finalised:         {"yes" if reader.finalised else "no (not closed: recovered)"}',
    ]
    if reader.damage:
        lines.append(f'Skipped:           {reader.skipped_chunks} damaged chunk(s), '
                     f'{reader.orphan_messages} message(s) without channel')
    for problem in reader.damage:
        lines.append(f'Damage:            {problem}')
    if reader.damage or not reader.finalised:
        lines.append(f'Repair:            scripts/repair {reader.path} OUT writes a finalised '
                     f'file other tools open')
    lines.append('Topic information:')
    width = max((len(name) for name in reader.topics), default=0)
    for name, topic in reader.topics.items():
        lines.append(f'  {name:<{width}}  {topic.type}  count {topic.message_count}  '
                     f'{topic.message_encoding}  qos {_qos_text(topic.offered_qos_profiles)}')
    for name, values in reader.metadata.items():
        if name == ROSBAG2_METADATA_NAME:
            lines.append(f'Metadata {name!r}:   serialized_metadata '
                         f'({len(values.get("serialized_metadata", ""))} characters)')
            continue
        lines.append(f'Metadata {name!r}:')
        for key, value in values.items():
            lines.append(f'  {key}: {decode_setting(value)!r}')
    return '\n'.join(lines)


def main(argv=None):
    """Entry point of ``scripts/info``; returns the exit code (1 if a file could not be read)."""
    parser = argparse.ArgumentParser(prog='info', description='Describe MCAP logs.')
    parser.add_argument('files', nargs='+', help='.mcap files or rosbag2 bag directories')
    parser.add_argument('--recover', action='store_true',
                        help='describe what can be read from damaged files')
    args = parser.parse_args(argv)
    status = 0
    for index, path in enumerate(args.files):
        if index:
            print()
        try:
            reader = BagReader(path, recover=args.recover)
            # info is for people checking a log: read every chunk so damage cannot hide.
            reader.verify()
            print(describe(reader))
        except BagError as error:
            print(f'info: {error}', file=sys.stderr)
            status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
