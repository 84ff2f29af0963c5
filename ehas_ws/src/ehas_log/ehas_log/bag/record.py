"""Record topics of a live ROS graph to MCAP, like ``ros2 bag record -s mcap``.

Usage: ``scripts/record [TOPIC ...] [-a] [-o NAME] [--compression zstd|lz4|none] ...``

Output: a rosbag2 bag directory ``NAME/`` (``metadata.yaml`` written when the file is finalised,
beside ``NAME_0.mcap``), as ``ros2 bag record -s mcap -o NAME`` writes it; a name ending in
``.mcap`` asks for a bare MCAP file instead.

The graph is polled every ``--discovery-interval`` seconds: with ``-a`` every topic that appears
is subscribed, otherwise the listed topics are subscribed as soon as a publisher shows their type.
Each subscription requests the QoS that matches all publishers seen (rosbag2's rule: reliable and
transient_local only if every publisher offers them) and the channel stores their offered
profiles. Messages are taken as CDR bytes (no deserialisation); log time is the DDS reception
time (with ``--use-sim-time``: the ROS clock, i.e. ``/clock``, when the callback runs), publish
time the DDS source timestamp.

SIGINT or SIGTERM stop discovery, take every message the middleware received up to the signal
(see :meth:`Recorder.catch_up`), then finalise the file. No chunk spans more than
``--max-chunk-interval`` seconds of log time, and every completed chunk goes to the OS at once:
after SIGKILL less than that much data is lost, plus what was not yet taken. A start that fails
(bad option, unwritable path, ROS arguments) leaves no file behind.
"""
import argparse
import datetime
import re
import sys
import threading
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
import yaml

from ehas_graph.contract import RELIABLE_REPAIR_S
from ehas_graph.runtime import stop_signals

from . import msgdefs, qos
from .capture import message_times, offered_profiles, take_all
from .cli import chunk_size_argument, split_ros_args
from .errors import BagError
from .writer import COMPRESSIONS, DEFAULT_CHUNK_SIZE, BagWriter

#: Subscription queue depth. rosbag2 requests 10; a Python process can lag behind a sim-mode
#: lockstep at several times real time for a moment, and the DDS layer then drops what does not
#: fit, so the queue is as deep as the graph's publisher histories (it only costs memory while
#: the recorder catches up).
QUEUE_DEPTH = 5000
#: Seconds between executor passes (discovery and flush timers) while messages keep arriving.
SERVICE_INTERVAL = 0.02
#: Default longest log time one chunk spans, s: the loss bound after SIGKILL (docs/logging.md).
DEFAULT_MAX_CHUNK_INTERVAL = 0.05
#: Shortest period of the wall-clock flush of the open chunk, s.
IDLE_FLUSH_PERIOD = 1.0
#: After a stop signal, a silent topic (no message in the last DRAIN_ACTIVE s before it) or one
#: without publishers counts as drained after this long without a message, s.
DRAIN_QUIET = 0.1
#: A topic with a message in this window before the stop signal counts as active, s.
DRAIN_ACTIVE = 1.0
#: Longest time the drain after a stop signal takes, s (a second signal ends it at once).
DRAIN_TIMEOUT = 5.0
#: Poll period of the drain while nothing is waiting, s.
DRAIN_POLL = 0.001
_NS_PER_S = 1_000_000_000


class Recorder(Node):
    """Node that subscribes to topics as they appear and writes every message to a BagWriter.

    Parameters
    ----------
    writer : BagWriter
        Open writer; the recorder adds topics and messages, the caller closes it.
    topics : sequence of str
        Topics to record (relative names are resolved in the node's namespace); empty with
        ``all_topics``.
    all_topics : bool
        Record every topic that appears.
    exclude : str, optional
        Regular expression of topic names not to record.
    discovery_interval : float
        Graph polling period, s.
    max_chunk_interval : float
        Longest log time a chunk spans, s (the writer's ``max_chunk_duration_ns``, set by the
        caller); also the period of the wall-clock flush of the open chunk, at least
        :data:`IDLE_FLUSH_PERIOD`.
    use_sim_time : bool
        Log times from ``/clock``.
    """

    def __init__(self, writer, topics=(), all_topics=False, exclude=None,
                 discovery_interval=0.5, max_chunk_interval=DEFAULT_MAX_CHUNK_INTERVAL,
                 use_sim_time=False):
        super().__init__(f'ehas_recorder_{id(self) % 100000}',
                         parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)],
                         start_parameter_services=False)
        self.writer = writer
        self._use_sim_time = use_sim_time
        self._wanted = {self.resolve_topic_name(t) for t in topics}
        self._all = all_topics
        self._exclude = exclude_pattern(exclude)
        self._recorded = {}
        self._takers = []
        self._warned = set()
        # Per topic, the older of the publish and reception time of the newest message taken.
        self._newest = {}
        # Steady clock: with sim time a ROS-clock timer would not fire before the first /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(discovery_interval, self.discover, clock=steady)
        # The writer bounds the log time a chunk spans (the loss after SIGKILL); this timer only
        # hands an idle graph's last messages to the OS. Not faster: while messages keep
        # arriving the executor serves one callback per pass, and /clock (sim time) needs them.
        self.create_timer(max(max_chunk_interval, IDLE_FLUSH_PERIOD), self.writer.flush,
                          clock=steady)
        self.discover()

    def _selected(self, topic):
        if self._exclude is not None and self._exclude.fullmatch(topic):
            return False
        return self._all or topic in self._wanted

    def discover(self):
        """Subscribe to selected topics that appeared since the last poll."""
        for topic, type_names in self.get_topic_names_and_types():
            if topic in self._recorded or not self._selected(topic):
                continue
            if len(type_names) != 1:
                self._warn_once(topic, f'topic {topic} has several types {type_names}; skipped')
                continue
            type_name = type_names[0]
            try:
                message_class = msgdefs.message_class(type_name)
                msgdefs.message_definition(type_name)
            except BagError as error:
                self._warn_once(topic, f'topic {topic} not recorded: {error}')
                continue
            offered = offered_profiles(self, topic)
            if not offered:
                continue
            self.writer.add_topic(topic, type_name, offered)
            callback = self._callback_for(topic)
            subscription = self.create_subscription(
                message_class, topic, callback, qos.request_for_offers(offered, QUEUE_DEPTH),
                raw=True)
            self._recorded[topic] = subscription
            self._takers.append((topic, subscription.handle, message_class, callback))
            self.get_logger().info(f'recording {topic} [{type_name}]')

    def drain(self):
        """Write every message waiting in the subscriptions; return how many.

        The executor dispatches one message per pass at a cost of a few hundred us, far too
        slow for a sim-mode graph publishing tens of thousands of messages a second; a direct
        take costs a few us.
        """
        return sum(take_all(handle, message_class, callback)
                   for _, handle, message_class, callback in self._takers)

    def stop_discovery(self):
        """Subscribe to nothing new (the stop path: the topics recorded so far are drained)."""
        self._discovery.cancel()

    def catch_up(self, cutoff_ns, timeout=DRAIN_TIMEOUT, abort=None):
        """Write what the middleware received before ``cutoff_ns``; return the topics left behind.

        A topic is drained once a message taken from it was both published and received at or
        after ``cutoff_ns`` (wall clock, ns): a reliable reader delivers a publisher's samples in
        order, so nothing published before the cutoff is still on its way. Without such a
        message, a topic is drained after :data:`DRAIN_QUIET` s without messages if it was
        silent before the cutoff or has no publishers left, else after
        :data:`~ehas_graph.contract.RELIABLE_REPAIR_S` s (samples waiting for a retransmission).

        Parameters
        ----------
        cutoff_ns : int
            Wall-clock time of the stop request, ns since the epoch.
        timeout : float
            Longest time spent, s.
        abort : callable, optional
            Returns True to give up at once (a second stop signal).

        Returns
        -------
        list of str
            Topics not drained when the time ran out or ``abort`` said so (empty normally).
        """
        start = time.monotonic()
        active_since = cutoff_ns - int(DRAIN_ACTIVE * _NS_PER_S)
        active = {topic for topic in self._recorded if self._newest.get(topic, 0) > active_since}
        last_taken = dict.fromkeys(self._recorded, start)
        pending = set(self._recorded)
        while pending:
            now = time.monotonic()
            for topic, handle, message_class, callback in self._takers:
                if take_all(handle, message_class, callback):
                    last_taken[topic] = now
            pending = {topic for topic in pending
                       if self._newest.get(topic, 0) < cutoff_ns
                       and not self._drained_by_silence(topic, now - last_taken[topic],
                                                        topic in active)}
            if not pending or now - start >= timeout or (abort is not None and abort()):
                break
            time.sleep(DRAIN_POLL)
        return sorted(pending)

    def _drained_by_silence(self, topic, silent_for, active):
        if silent_for < DRAIN_QUIET:
            return False
        return not active or silent_for >= RELIABLE_REPAIR_S or self.count_publishers(topic) == 0
    def _warn_once(self, topic, text):
        if topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warning(text)

    def _callback_for(self, topic):
        clock = self.get_clock()
        write = self.writer.write
        # Wall-clock logs use the DDS reception time: the Python executor may take a message
        # milliseconds later under load, which would distort the recorded timing. Sim-time logs
        # need the ROS clock (reception time is wall time).
        use_reception_time = not self._use_sim_time
        newest = self._newest

        def callback(data, info):
            received, published, sequence = message_times(info)
            newest[topic] = min(published or received, received)
            write(topic, data, received if use_reception_time else clock.now().nanoseconds,
                  publish_time_ns=published, sequence=sequence)
        return callback

    @property
    def recorded_topics(self):
        """Topics subscribed so far."""
        return sorted(self._recorded)


def exclude_pattern(text):
    """Compiled ``--exclude`` expression (None for none); :class:`BagError` if it is invalid."""
    if not text:
        return None
    try:
        return re.compile(text)
    except re.error as error:
        raise BagError(f'-x/--exclude {text!r} is not a valid regular expression ({error})') \
            from None


def _metadata_pairs(pairs):
    settings = {}
    for pair in pairs:
        key, separator, value = pair.partition('=')
        if not separator or not key:
            raise BagError(f'--metadata {pair!r} is not KEY=VALUE')
        settings[key] = yaml.safe_load(value) if value else ''
    return settings


def _positive(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = float('nan')
        if not value > 0 or value == float('inf'):
            raise argparse.ArgumentTypeError(f'{name} {text!r} is not allowed; use a positive '
                                             'finite number of seconds')
        return value
    return parse


def build_parser():
    """Command-line interface of ``scripts/record``."""
    parser = argparse.ArgumentParser(
        prog='record', description='Record ROS 2 topics to an MCAP file (rosbag2 ros2 profile).')
    parser.add_argument('topics', nargs='*', help='topics to record (or -a)')
    parser.add_argument('-a', '--all', action='store_true', help='record every topic')
    parser.add_argument('-x', '--exclude', help='regular expression of topics not to record')
    parser.add_argument('-o', '--output', help='output bag directory (metadata.yaml and '
                        'NAME_0.mcap, as ros2 bag record -s mcap; default '
                        'rosbag2_YYYY_MM_DD-HH_MM_SS) or, ending in .mcap, a bare MCAP file; '
                        'must not exist')
    parser.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd',
                        help='chunk compression (default zstd)')
    parser.add_argument('--chunk-size', type=chunk_size_argument, default=DEFAULT_CHUNK_SIZE,
                        help=f'chunk size in bytes (default {DEFAULT_CHUNK_SIZE})')
    parser.add_argument('--max-chunk-interval', type=_positive('--max-chunk-interval'),
                        default=DEFAULT_MAX_CHUNK_INTERVAL,
                        help='longest log time one chunk spans, so the most data a SIGKILL '
                        f'loses, s (default {DEFAULT_MAX_CHUNK_INTERVAL})')
    parser.add_argument('--discovery-interval', type=_positive('--discovery-interval'),
                        default=0.5, help='graph polling period, s (default 0.5)')
    parser.add_argument('--use-sim-time', action='store_true', help='log time from /clock')
    parser.add_argument('--metadata', action='append', default=[], metavar='KEY=VALUE',
                        help='run setting for the ehas metadata record (YAML value; repeatable)')
    return parser


def _start_error(text):
    # One line, no traceback: the user only has to fix the command line.
    print(f'record: {text}', file=sys.stderr, flush=True)
    return 2


def main(argv=None):
    """Entry point of ``scripts/record``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    tool_args, ros_args = split_ros_args(argv)
    args = parser.parse_args(tool_args)
    if not args.all and not args.topics:
        parser.error('give topics to record or -a/--all')
    output = args.output or datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    try:
        settings = _metadata_pairs(args.metadata)
        exclude_pattern(args.exclude)
    except BagError as error:
        return _start_error(error)
    stop = threading.Event()
    signals = []

    def request_stop(signum):
        signals.append(time.time_ns())
        stop.set()

    # Installed before the file exists: rclpy's handlers would shut the context down while a
    # message may be half written, and a default SIGINT would skip the drain and finalisation.
    with stop_signals(on_signal=request_stop):
        writer = recorder = None
        try:
            try:
                rclpy.init(args=['record'] + ros_args,
                           signal_handler_options=SignalHandlerOptions.NO)
            except RuntimeError as error:
                return _start_error(f'ROS arguments {ros_args} rejected: '
                                    f'{str(error).splitlines()[0]}')
            try:
                writer = BagWriter(
                    output, settings, compression=args.compression, chunk_size=args.chunk_size,
                    max_chunk_duration_ns=int(args.max_chunk_interval * _NS_PER_S),
                    directory=not output.endswith('.mcap'))
            except BagError as error:
                return _start_error(error)
            try:
                recorder = Recorder(writer, args.topics, args.all, args.exclude,
                                    args.discovery_interval, args.max_chunk_interval,
                                    args.use_sim_time)
            except (BagError, RuntimeError, ValueError) as error:
                # Nothing was recorded yet: leave no file that would block the same command.
                writer.discard()
                return _start_error(f'could not start: {error}')
            print(f'record: recording to {output} (chunk size {args.chunk_size} B, at most '
                  f'{args.max_chunk_interval} s of log time per chunk, {args.compression})',
                  file=sys.stderr, flush=True)
            executor = SingleThreadedExecutor()
            executor.add_node(recorder)
            next_service = 0.0
            while not stop.is_set():
                took = recorder.drain()
                now = time.monotonic()
                if not took or now >= next_service:
                    # Idle: block until something arrives (the wait also serves the timers).
                    executor.spin_once(timeout_sec=0.0 if took else 0.1)
                    next_service = now + SERVICE_INTERVAL
            recorder.stop_discovery()
            before = sum(writer.message_counts.values())
            started = time.monotonic()
            behind = recorder.catch_up(signals[0], abort=lambda: len(signals) > 1)
            print(f'record: stop requested; took '
                  f'{sum(writer.message_counts.values()) - before} waiting messages in '
                  f'{1e3 * (time.monotonic() - started):.0f} ms'
                  + (f'; not caught up on {behind}' if behind else ''), file=sys.stderr,
                  flush=True)
        finally:
            if recorder is not None:
                writer.close()
                recorder.destroy_node()
            rclpy.try_shutdown()
    counts = writer.message_counts
    print(f'record: wrote {sum(counts.values())} messages on {len(counts)} topics to {output}: '
          f'{counts}', file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
