"""What a graph client records: the messages of one episode as received, and its samples.

:class:`EpisodeRecorder` owns the client's raw subscriptions (the contract topics of one
namespace and ``/clock``) and takes their messages directly with their message info
(``bag.capture``); during an episode each message goes into the :class:`Recording`'s
:class:`~ehas_log.bag.capture.MessageLog` as received (the episode's MCAP log) and the
lockstep topics are also decoded by the CDR fast path into stamped samples (the ITAE's arrays).
"""
import bisect
import math

import rclpy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import String

from ehas_graph import contract
from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT, clock_remappings, qos
from ehas_graph.messages import JOINT_STATE_FIELDS, JointStateLayout, WrenchStampedLayout, \
    joint_value, read_force_x
from ehas_graph.stamps import stamp_to_ns
from ehas_log.bag.capture import MessageLog, take_all
from ehas_pso_tuner.errors import GraphError


class RecordingIncomplete(GraphError):
    """Samples of a completed episode never reached this client (see RECORD_RETRIES)."""


class Recording:
    """Stamped samples of one episode, kept by stamp (ns).

    A sim-mode state or command can arrive twice with the same stamp: the plant re-sends a state
    whose command is late or lost, and the controller answers it again with the same command.
    Such repeats are equal to the first copy; a second value for a stamp is a conflict.
    """

    def __init__(self, log=None):
        #: The episode's messages as received (``bag.capture.MessageLog``).
        self.log = MessageLog({}) if log is None else log
        self.state = {}
        self.reference = {}
        self.command = {}
        #: Stamp of every command received, repeats included (realtime: held commands repeat
        #: their sample's stamp), to count the controller's periods.
        self.command_stamps = []
        self.load = {}
        self.conflicts = 0
        # Feedback stamps in arrival order not yet checked against the limits.
        self.unchecked = []
        self.latest_reference = None
        #: Stamps of ``reference``, sorted.
        self.reference_stamps = []

    def put(self, table, stamp, value):
        """File ``value`` under ``stamp`` (ns) in ``table``; a different repeat is a conflict."""
        if table is self.reference and stamp not in table:
            bisect.insort(self.reference_stamps, stamp)
        if table.get(stamp, value) != value:
            self.conflicts += 1
        table[stamp] = value

    def reference_held(self, stamp):
        """Reference position (m) in effect at ``stamp`` (ns): the newest stamped at or before it
        (the first one for an earlier stamp); None before any reference."""
        stamps = self.reference_stamps
        if not stamps:
            return None
        index = max(bisect.bisect_right(stamps, stamp) - 1, 0)
        return self.reference[stamps[index]][0]

    def on_state(self, data):
        """File a serialized ``actuator/state``: position, velocity, force (NaN: ignored)."""
        stamp, (position, velocity, force) = read_joint(data, STATE_LAYOUT)
        if math.isnan(position):
            return
        self.put(self.state, stamp, (position, velocity, force))
        self.unchecked.append(stamp)

    def on_reference(self, data):
        """File a serialized ``scenario/reference``: position and rate (NaN: ignored)."""
        stamp, (position, rate) = read_joint(data, REFERENCE_LAYOUT)
        if math.isnan(position):
            return
        self.put(self.reference, stamp, (position, rate))
        if self.latest_reference is None or stamp >= self.latest_reference[0]:
            self.latest_reference = (stamp, position)

    def on_command(self, data):
        """File a serialized ``actuator/valve_command`` (its stamp is counted even if NaN)."""
        stamp, (command,) = read_joint(data, COMMAND_LAYOUT, VALVE_JOINT)
        self.command_stamps.append(stamp)
        if not math.isnan(command):
            self.put(self.command, stamp, command)

    def on_load(self, data):
        """File a serialized ``scenario/load``: the force along x."""
        self.put(self.load, *read_force_x(data, LOAD_LAYOUT))


#: Layouts the graph's publishers use (docs/architecture.md topic contract): the fast path.
STATE_LAYOUT = JointStateLayout([PISTON_JOINT], (1, 1, 1))
REFERENCE_LAYOUT = JointStateLayout([PISTON_JOINT], (1, 1, 0))
COMMAND_LAYOUT = JointStateLayout([VALVE_JOINT], (0, 0, 1))
LOAD_LAYOUT = WrenchStampedLayout(PISTON_JOINT)


def read_joint(data, layout, joint=PISTON_JOINT):
    """``(stamp_ns, values)`` of ``joint`` from serialized JointState ``data``.

    ``values`` holds the entries of the fields ``layout`` carries (position, velocity, effort
    order). Any other valid message, e.g. from a driver with more joints, is deserialized and
    searched by joint name (NaN for what it lacks).
    """
    decoded = layout.decode(data)
    if decoded is not None:
        return decoded
    msg = deserialize_message(data, JointState)
    values = tuple(joint_value(msg.name, getattr(msg, field), joint)
                   for field, count in zip(JOINT_STATE_FIELDS, layout.counts) if count)
    return stamp_to_ns(msg.header.stamp), values


class EpisodeRecorder:
    """The raw subscriptions of a graph client, on a node of their own, and the open Recording.

    Topics: ``actuator/state``, ``scenario/reference`` (and ``actuator/valve_command``,
    ``scenario/load``) decoded and logged; ``actuator/diagnostics``, ``episode/status`` and the
    copy's clock (``/clock``, or ``/<namespace>/clock`` where the launcher remaps it) logged.

    The node is on no executor: :meth:`poll` takes every waiting message directly (a few us
    each, with the message info that rclpy's events executor does not pass to a callback), so
    the client keeps up with a lockstep several times faster than real time.

    Parameters
    ----------
    context : rclpy.context.Context
    namespace : str
        The graph copy's namespace (``''`` for the root).
    record_command_and_load : bool
        Also subscribe to ``actuator/valve_command`` and ``scenario/load``.
    """

    def __init__(self, context, namespace, record_command_and_load):
        self.namespace = namespace
        self.node = rclpy.create_node(
            f'graph_client_recorder_{id(self):x}', namespace='/' + namespace if namespace
            else '/', context=context, start_parameter_services=False)
        decoded = [(contract.STATE_TOPIC, JointState, Recording.on_state),
                   (contract.REFERENCE_TOPIC, JointState, Recording.on_reference)]
        if record_command_and_load:
            decoded += [(contract.VALVE_COMMAND_TOPIC, JointState, Recording.on_command),
                        (contract.LOAD_TOPIC, WrenchStamped, Recording.on_load)]
        logged_only = [(contract.DIAGNOSTICS_TOPIC, JointState, None, 'recorded'),
                       (contract.STATUS_TOPIC, String, None, 'status'),
                       (contract.CLOCK_TOPIC, Clock, None, 'recorded')]
        #: Absolute topic -> message type of every subscribed topic (the log's topics).
        self.types = {}
        self._takers = []
        for topic, message_class, decode, profile in (
                [(*entry, 'recorded') for entry in decoded] + logged_only):
            name = self.full_name(topic)
            subscription = self.node.create_subscription(
                message_class, name, _taken_by_poll, qos(profile), raw=True)
            module = message_class.__module__.split('.')[0]
            self.types[name] = f'{module}/msg/{message_class.__name__}'
            self._takers.append((subscription.handle, message_class,
                                 self._keeper(name, decode)))
        #: The Recording of the running episode (None: messages are dropped).
        self.recording = None

    def full_name(self, name):
        """Absolute name of the graph name ``name`` in this namespace (``/clock``: the copy's)."""
        if name.startswith('/'):
            return dict(clock_remappings(self.namespace)).get(name, name)
        return f'/{self.namespace}/{name}' if self.namespace else f'/{name}'

    def _keeper(self, topic, decode):
        def keep(data, info):
            recording = self.recording
            # Messages outside a recording (between episodes) are dropped.
            if recording is not None:
                recording.log.append(topic, data, info)
                if decode is not None:
                    decode(recording, data)
        return keep

    def start(self):
        """Drop what is waiting, open a new :class:`Recording` and return it."""
        self.recording = None
        self.poll()
        self.recording = Recording(MessageLog(self.types))
        return self.recording

    def stop(self):
        """Close the open Recording (its log gets the topics' offered QoS); return it or None."""
        recording, self.recording = self.recording, None
        if recording is not None:
            recording.log.capture_offers(self.node)
        return recording

    def poll(self):
        """Take every waiting message of every subscription; return how many."""
        return sum(take_all(handle, message_class, keep)
                   for handle, message_class, keep in self._takers)

    def close(self):
        """Destroy the node and its subscriptions; a later :meth:`poll` takes nothing."""
        # The events executor may still run a drain timer's event queued before the client
        # destroyed that timer: it then polled the destroyed subscriptions ("subscription
        # pointer is invalid" in a later client on the same node; docs/performance-log.md).
        self._takers = []
        self.node.destroy_node()


def _taken_by_poll(data):
    """Subscription callback never called: the node is on no executor (see EpisodeRecorder)."""
