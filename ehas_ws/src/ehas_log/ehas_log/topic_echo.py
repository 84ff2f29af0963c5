"""``topic_echo``: print the messages of a ROS 2 topic, like ``ros2 topic echo``.

The message type is discovered from the graph unless ``--type`` is given; the subscription's QoS
follows the publishers (reliable and transient-local only when every publisher offers it, as
``ros2 topic echo`` does), so latched topics such as ``episode/status`` deliver their last message.
Messages print as YAML-like blocks separated by ``---``; ``--csv FIELDS`` prints one line per
message with the chosen fields instead (a header line first). Exit codes: 0 success, 2 usage
error, 3 topic or type not found.

Examples::

    topic_echo /actuator/state --once
    topic_echo /copy1/episode/status --type std_msgs/msg/String
    topic_echo /actuator/state --count 100 --csv header.stamp.sec,header.stamp.nanosec,position[0]
"""
import argparse
import importlib
import math
import os
import re
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ehas_log.errors import ToolError

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_NOT_FOUND = 3


class TopicEchoError(ToolError):
    """A request the tool could not complete; ``exit_code`` says why (see module doc)."""

    def __init__(self, message, exit_code=EXIT_USAGE):
        super().__init__(message, exit_code)


def import_message_type(type_name):
    """Return the message class for ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises
    ------
    TopicEchoError
        If the name is malformed or the package or type is not installed.
    """
    parts = type_name.strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise TopicEchoError(f'--type {type_name!r} is not a message type: use pkg/msg/Type, '
                             f'e.g. sensor_msgs/msg/JointState')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError):
        raise TopicEchoError(f'message type {type_name!r} is not installed here (only '
                             f'common_interfaces, std_srvs and rcl_interfaces types are)',
                             EXIT_NOT_FOUND) from None


def _is_message(value):
    return hasattr(value, 'get_fields_and_field_types')


def _scalar(value):
    if isinstance(value, str):
        return repr(value) if value == '' or value != value.strip() or ':' in value else value
    if isinstance(value, float) and not math.isfinite(value):
        return {math.inf: '.inf', -math.inf: '-.inf'}.get(value, '.nan')
    return str(value)


def format_message(msg, indent=0):
    """Return ``msg`` as the YAML-like text ``ros2 topic echo`` prints (without ``---``)."""
    pad = '  ' * indent
    lines = []
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if _is_message(value):
            lines += [f'{pad}{field}:', format_message(value, indent + 1)]
            continue
        if hasattr(value, 'tolist'):
            value = value.tolist()
        if isinstance(value, (list, tuple)):
            if not value:
                lines.append(f'{pad}{field}: []')
                continue
            lines.append(f'{pad}{field}:')
            for item in value:
                if _is_message(item):
                    body = format_message(item, indent + 1).lstrip()
                    lines.append(f'{pad}- {body}')
                else:
                    lines.append(f'{pad}- {_scalar(item)}')
            continue
        lines.append(f'{pad}{field}: {_scalar(value)}')
    return '\n'.join(lines)


_PATH_PART = re.compile(r'^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$')


def parse_fields(text):
    """Parse ``--csv`` field paths (``a.b.c``, ``position[0]``) into lists of (name, index)."""
    paths = []
    for raw in text.split(','):
        parts = []
        for part in raw.strip().split('.'):
            match = _PATH_PART.match(part)
            if not match:
                raise TopicEchoError(f'--csv field {raw.strip()!r} is not a field path: use '
                                     f'dotted names with optional [index], e.g. '
                                     f'header.stamp.sec or position[0]')
            parts.append((match.group(1), None if match.group(2) is None else int(match.group(2))))
        paths.append(parts)
    return paths


def extract_field(msg, path, label):
    """Return the CSV text of one field path of ``msg`` (arrays joined with ``;``)."""
    value = msg
    for name, index in path:
        if not _is_message(value) or name not in value.get_fields_and_field_types():
            raise TopicEchoError(f'--csv field {label!r}: {type(value).__name__} has no field '
                                 f'{name!r}')
        value = getattr(value, name)
        if index is not None:
            if index >= len(value):
                return ''
            value = value[index]
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return ';'.join(str(v) for v in value)
    if _is_message(value):
        raise TopicEchoError(f'--csv field {label!r} is a message, not a value: name one of its '
                             f'fields {list(value.get_fields_and_field_types())}')
    return str(value)


def publisher_qos(node, topic, depth=10):
    """Return a QoS compatible with every publisher on ``topic`` (``ros2 topic echo`` rule).

    Without known publishers (``--type`` given before the topic exists) the subscription is
    reliable and volatile: it matches reliable writers, which every node of this project uses.
    """
    infos = node.get_publishers_info_by_topic(topic)
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def discover_type(node, topic, timeout):
    """Wait up to ``timeout`` s for ``topic`` to appear; return its single type name."""
    deadline = time.monotonic() + timeout
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types and node.count_publishers(topic):
            if len(types) > 1:
                raise TopicEchoError(f'topic {topic} has several types {types}: choose one with '
                                     f'--type')
            return types[0]
        if time.monotonic() > deadline:
            published = sorted(name for name, _ in node.get_topic_names_and_types()
                               if node.count_publishers(name))
            raise TopicEchoError(
                f'topic {topic} has no publisher after {timeout:g} s: the node may not be running '
                f'or runs on another ROS_DOMAIN_ID (here '
                f'{os.environ.get("ROS_DOMAIN_ID", "0 (unset)")}); give --type to wait for it '
                f'anyway. Topics with publishers: {", ".join(published) or "none"}',
                EXIT_NOT_FOUND)
        rclpy.spin_once(node, timeout_sec=0.05)


def build_parser():
    """Return the command-line parser of the tool."""
    parser = argparse.ArgumentParser(prog='topic_echo', description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('topic', help='topic name (relative names resolve against /)')
    parser.add_argument('--type', dest='type_name', help='message type, e.g. std_msgs/msg/String '
                        '(default: discovered from the graph)')
    parser.add_argument('--once', action='store_true', help='print one message and exit')
    parser.add_argument('--count', type=int, help='print N messages and exit')
    parser.add_argument('--csv', metavar='FIELDS',
                        help='comma-separated field paths to print as CSV, e.g. position[0]')
    parser.add_argument('--timeout', type=float, default=5.0,
                        help='seconds to wait for the topic to appear (default 5)')
    parser.add_argument('--max-wait', type=float,
                        help='exit with code 3 if no message arrives for this many seconds')
    return parser


def main(argv=None):
    """Entry point of ``topic_echo`` (see the module doc)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.count is not None and args.count < 1:
        parser.error(f'--count {args.count} is not allowed: use a positive integer')
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        parser.error(f'--timeout {args.timeout} is not allowed: use a positive number of seconds')
    if args.max_wait is not None and not (args.max_wait > 0 and math.isfinite(args.max_wait)):
        parser.error(f'--max-wait {args.max_wait} is not allowed: use a positive number of '
                     f'seconds')
    limit = 1 if args.once else args.count
    topic = args.topic if args.topic.startswith('/') else '/' + args.topic
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        fields = parse_fields(args.csv) if args.csv else None
        node = rclpy.create_node(f'topic_echo_{os.getpid()}', start_parameter_services=False)
        msg_type = import_message_type(args.type_name or discover_type(node, topic,
                                                                       args.timeout))
        received = []

        def on_message(msg):
            if limit is not None and len(received) >= limit:
                return
            received.append(time.monotonic())
            if fields is None:
                print(format_message(msg) + '\n---', flush=True)
            else:
                print(','.join(extract_field(msg, path, label) for path, label
                               in zip(fields, args.csv.split(','))), flush=True)

        if fields is not None:
            print(','.join(label.strip() for label in args.csv.split(',')), flush=True)
        node.create_subscription(msg_type, topic, on_message, publisher_qos(node, topic))
        last = time.monotonic()
        while limit is None or len(received) < limit:
            rclpy.spin_once(node, timeout_sec=0.1)
            last = received[-1] if received else last
            if args.max_wait is not None and time.monotonic() - last > args.max_wait:
                raise TopicEchoError(f'no message on {topic} for {args.max_wait:g} s',
                                     EXIT_NOT_FOUND)
        return EXIT_OK
    except TopicEchoError as exc:
        print(f'topic_echo: {exc}', file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
