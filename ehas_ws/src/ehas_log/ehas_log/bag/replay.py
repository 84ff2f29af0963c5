"""Replay an MCAP log onto a live graph, like ``ros2 bag play``.

Usage: ``scripts/replay FILE [--rate R] [--loop] [--topics T ...] [--remap OLD:=NEW ...]
[--start-offset S] [--clock [HZ]] [--scenario-only] [--restamp] [--delay S]``

Messages are published as their recorded CDR bytes in log-time order; message i goes out at wall
time ``t0 + (log_i - log_first - start_offset) / rate``. Each topic is offered the QoS recorded
for its publishers (rosbag2's rule, see :func:`ehas_log.bag.qos.offer_for_recorded`).
``--clock`` publishes ``/clock`` with the log time being played (a recorded ``/clock`` is then not
replayed). ``--scenario-only`` replays just ``scenario/reference`` and ``scenario/load`` (in any
namespace) with their stamps rewritten to the player's clock, so a recorded duty cycle drives a
new closed-loop run of a realtime graph.
"""
import argparse
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from ehas_graph.runtime import stop_signals

from . import msgdefs, qos
from .cli import split_ros_args
from .errors import BagError
from .reader import BagReader
from .writer import trimmed_serialization

SCENARIO_TOPICS = ('scenario/reference', 'scenario/load')
#: Publisher history. rosbag2 offers depth 10; a reliable writer can only retransmit what its
#: history still holds, so a subscriber starved of CPU for a moment would lose samples. Depth
#: does not affect QoS matching.
HISTORY_DEPTH = 1000
#: Longest wait at the end for subscribers to acknowledge the last samples, s.
ACK_TIMEOUT = 5.0
CLOCK_TOPIC = '/clock'
_NS_PER_S = 1_000_000_000


def parse_remaps(remaps):
    """Parse ``OLD:=NEW`` pairs into a dict (names as given, relative names get ``/``)."""
    table = {}
    for remap in remaps:
        old, separator, new = remap.partition(':=')
        if not separator or not old or not new:
            raise BagError(f'--remap {remap!r} is not OLD:=NEW')
        table['/' + old.lstrip('/')] = '/' + new.lstrip('/')
    return table


def scenario_topics(reader):
    """Topics of ``reader`` that are the contract's scenario topics (in any namespace)."""
    found = [t for t in reader.topics if any(t.endswith('/' + s) for s in SCENARIO_TOPICS)]
    if not found:
        raise BagError(f'{reader.path}: no scenario topics ({", ".join(SCENARIO_TOPICS)}) in the '
                       f'file; topics: {sorted(reader.topics)}')
    return found


class Player(Node):
    """Publishes the messages of an MCAP log with their original timing.

    Parameters
    ----------
    reader : BagReader
        The log.
    topics : sequence of str, optional
        Topics to play (all if None).
    remaps : dict, optional
        Recorded topic name to published topic name.
    rate : float
        Playback speed factor (2 = twice as fast).
    start_offset : float
        Seconds of the log skipped at the start, s.
    clock_rate : float, optional
        Publish ``/clock`` at this rate, Hz (None: no clock).
    restamp : bool
        Set ``header.stamp`` of messages that have one to the player's clock at publication.
    """

    def __init__(self, reader, topics=None, remaps=None, rate=1.0, start_offset=0.0,
                 clock_rate=None, restamp=False):
        super().__init__(f'ehas_player_{id(self) % 100000}', start_parameter_services=False)
        if not rate > 0:
            raise BagError(f'rate {rate!r} is not allowed; use a positive factor')
        if not start_offset >= 0:
            raise BagError(f'start offset {start_offset!r} s is not allowed; use >= 0 s')
        self.reader = reader
        self.rate = float(rate)
        self.restamp = restamp
        remaps = remaps or {}
        selected = reader.resolve_topics(topics) if topics is not None else set(reader.topics)
        if clock_rate is not None:
            selected.discard(CLOCK_TOPIC)
        self.clock_period = None if clock_rate is None else 1.0 / clock_rate
        self._clock_publisher = (self.create_publisher(Clock, CLOCK_TOPIC, 10)
                                 if clock_rate is not None else None)
        self._players = {}
        self._classes = {}
        #: Topic -> messages skipped because their CDR does not decode as the topic's type.
        self.undecodable = {}
        for name in sorted(selected):
            info = reader.topics[name]
            message_class = msgdefs.message_class(info.type)
            offered = qos.offer_for_recorded(qos.profiles_from_yaml(
                info.offered_qos_profiles, where=f'{reader.path} topic {name}'), HISTORY_DEPTH)
            self._players[name] = self.create_publisher(
                message_class, remaps.get(name, name), offered)
            self._classes[name] = message_class
        begin = reader.start_time_ns or 0
        if start_offset > 0 and start_offset * _NS_PER_S > reader.duration_ns:
            raise BagError(f'--start-offset {start_offset:g} s is beyond the end of '
                           f'{reader.path}, which spans {reader.duration_ns / _NS_PER_S:.3f} s')
        self._first_ns = begin + int(round(start_offset * _NS_PER_S))
        messages = reader.messages(sorted(selected), start_time_ns=self._first_ns, decoder=None,
                                   log_time_order=True)
        # Nothing that does not decode as its type reaches the graph (a damaged or forged log).
        self._messages = [m for m in messages if self._decodes(m)]
        self.published = 0

    def _decodes(self, message):
        try:
            deserialize_message(message.data, self._classes[message.topic])
        except (RuntimeError, UnicodeDecodeError, ValueError):  # rclpy's RMWError is a RuntimeError
            self.undecodable[message.topic] = self.undecodable.get(message.topic, 0) + 1
            return False
        return True

    @property
    def message_count(self):
        """Messages played per pass."""
        return len(self._messages)

    def wait_for_acknowledgements(self, timeout=ACK_TIMEOUT):
        """Wait until reliable subscribers acknowledged everything (or ``timeout`` s passed).

        Without it the last samples die with the process before a retransmission could reach a
        subscriber that missed them.
        """
        deadline = time.monotonic() + timeout
        for publisher in self._players.values():
            remaining = max(0.0, deadline - time.monotonic())
            publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * _NS_PER_S)))

    def publishers_matched(self):
        """Number of subscriptions matched on each played topic (for ``--wait-for-subscribers``).

        ``/clock`` counts when the player publishes it: a ``use_sim_time`` subscriber that has
        not matched it yet would stamp the first messages with time 0.
        """
        matched = {name: publisher.get_subscription_count()
                   for name, publisher in self._players.items()}
        if self._clock_publisher is not None:
            matched[CLOCK_TOPIC] = self._clock_publisher.get_subscription_count()
        return matched

    def _publish_clock(self, log_time_ns):
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(int(log_time_ns), _NS_PER_S)
        self._clock_publisher.publish(message)

    def _publish(self, message):
        data = message.data
        if self.restamp:
            decoded = deserialize_message(data, self._classes[message.topic])
            if hasattr(decoded, 'header'):
                decoded.header.stamp = self.get_clock().now().to_msg()
                data = trimmed_serialization(decoded)
        self._players[message.topic].publish(data)
        self.published += 1

    def play_once(self, stop):
        """Play the selected messages once; return False if ``stop`` was set meanwhile."""
        start_wall = time.monotonic()
        next_clock = start_wall
        index = 0
        while index < len(self._messages):
            if stop.is_set():
                return False
            message = self._messages[index]
            due = start_wall + (message.log_time_ns - self._first_ns) / _NS_PER_S / self.rate
            now = time.monotonic()
            if self._clock_publisher is not None and now >= next_clock:
                played_ns = self._first_ns + int((now - start_wall) * self.rate * _NS_PER_S)
                self._publish_clock(min(played_ns, message.log_time_ns))
                next_clock += self.clock_period
            if now >= due:
                self._publish(message)
                index += 1
                continue
            wake = due if self._clock_publisher is None else min(due, next_clock)
            stop.wait(max(0.0, wake - time.monotonic()))
        return True


def build_parser():
    """Command-line interface of ``scripts/replay``."""
    parser = argparse.ArgumentParser(prog='replay', description='Play an MCAP log onto the graph.')
    parser.add_argument('file', help='.mcap file or rosbag2 bag directory')
    parser.add_argument('-r', '--rate', type=float, default=1.0, help='speed factor (default 1)')
    parser.add_argument('-l', '--loop', action='store_true', help='repeat until interrupted')
    parser.add_argument('--topics', nargs='+', help='topics to play (default all)')
    parser.add_argument('--remap', nargs='+', default=[], metavar='OLD:=NEW',
                        help='publish a recorded topic under another name')
    parser.add_argument('--start-offset', type=float, default=0.0,
                        help='skip this many seconds at the start of the log, s')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                        help='publish /clock from the log time at HZ (default 40 Hz)')
    parser.add_argument('--scenario-only', action='store_true',
                        help='play only scenario/reference and scenario/load, restamped')
    parser.add_argument('--restamp', action='store_true',
                        help="set header.stamp to the player's clock at publication")
    parser.add_argument('-d', '--delay', type=float, default=0.0,
                        help='wait this long after creating the publishers, s')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until every played topic (and /clock with '
                        '--clock) has N subscribers')
    parser.add_argument('--recover', action='store_true',
                        help='play what can be read from a truncated or corrupted file')
    return parser


def main(argv=None):
    """Entry point of ``scripts/replay``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    tool_args, ros_args = split_ros_args(argv)
    args = parser.parse_args(tool_args)
    if args.clock is not None and not args.clock > 0:
        parser.error(f'--clock {args.clock} Hz is not allowed; use a positive rate')
    if not args.rate > 0:
        parser.error(f'--rate {args.rate} is not allowed; use a positive factor')
    if not args.start_offset >= 0:
        parser.error(f'--start-offset {args.start_offset} s is not allowed; use >= 0 s')
    try:
        reader = BagReader(args.file, recover=args.recover)
        topics = args.topics
        if args.scenario_only:
            topics = scenario_topics(reader)
        remaps = parse_remaps(args.remap)
    except BagError as error:
        print(f'replay: {error}', file=sys.stderr)
        return 2
    stop = threading.Event()
    rclpy.init(args=['replay'] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    player = None
    with stop_signals(on_signal=lambda signum: stop.set()):
        try:
            player = Player(reader, topics, remaps, args.rate, args.start_offset, args.clock,
                            restamp=args.restamp or args.scenario_only)
            deadline = time.monotonic() + args.delay
            while not stop.is_set() and (
                    time.monotonic() < deadline or args.wait_for_subscribers and min(
                        player.publishers_matched().values(), default=0)
                    < args.wait_for_subscribers):
                stop.wait(0.05)
            if reader.damage:
                print(f'replay: {args.file}: {len(reader.damage)} damaged part(s) skipped '
                      f'({reader.skipped_chunks} chunk(s), {reader.orphan_messages} message(s) '
                      f'without channel), first: {reader.damage[0]}', file=sys.stderr,
                      flush=True)
            if player.undecodable:
                print(f'replay: {args.file}: skipped {sum(player.undecodable.values())} '
                      f'message(s) whose CDR does not decode as their type: {player.undecodable}',
                      file=sys.stderr, flush=True)
            print(f'replay: playing {player.message_count} messages of {args.file} at rate '
                  f'{args.rate}', file=sys.stderr, flush=True)
            while player.play_once(stop) and args.loop:
                pass
            player.wait_for_acknowledgements()
        except BagError as error:
            print(f'replay: {error}', file=sys.stderr)
            return 2
        finally:
            if player is not None:
                print(f'replay: published {player.published} messages', file=sys.stderr,
                      flush=True)
                player.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
