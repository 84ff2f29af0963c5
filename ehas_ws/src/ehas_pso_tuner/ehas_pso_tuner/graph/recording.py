"""What a graph client records: stamped samples of one episode, decoded by the CDR fast path."""
import bisect

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT
from ehas_graph.messages import JOINT_STATE_FIELDS, JointStateLayout, WrenchStampedLayout, \
    joint_value
from ehas_graph.stamps import stamp_to_ns
from ehas_pso_tuner.errors import GraphError


class RecordingIncomplete(GraphError):
    """Samples of a completed episode never reached this client (see RECORD_RETRIES)."""


class Recording:
    """Stamped samples of one episode, kept by stamp (ns).

    A sim-mode state or command can arrive twice with the same stamp: the plant re-sends a state
    whose command is late or lost, and the controller answers it again with the same command.
    Such repeats are equal to the first copy; a second value for a stamp is a conflict.
    """

    def __init__(self):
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
