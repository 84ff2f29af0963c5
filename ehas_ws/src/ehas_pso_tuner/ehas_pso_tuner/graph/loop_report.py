"""What the realtime nodes of a graph copy report about their own loop, as the client reads it.

The controller's safety core and the loops' latencies are known only to the nodes: the client
reads them from ``/diagnostics`` (the controller publishes its status at once when it is armed
or disarmed, and every second) and from the plant's ``episode/status``. :class:`LoopReports`
(:class:`NodeStatuses`) keeps the newest statuses of one graph copy; :func:`disarm_ending` and
:func:`abort_ending` name why an episode ended (``ehas_graph.contract.EPISODE_ENDINGS``,
docs/interfaces.md "Episode results").
"""
import collections

from ehas_graph.contract import CONTROLLER, FAULT_CAUSES, PLANT, ROS_DIAGNOSTICS_TOPIC, qos
from ehas_graph.diagnostics import read_statuses

#: Reasons of the plant's ``aborted`` status that mean someone else stopped the episode.
INTERRUPTING_ABORTS = ('reset', 'shutdown')
#: Keys of a driver's (or the plant's) ``/diagnostics`` status that carry its applied commands'
#: latencies (docs/driver.md, "Reporting the loop latency").
APPLIED_LATENCIES = ('sample_to_apply', 'arrival_to_apply')
_SUMMARY_KEYS = ('median_s', 'p99_s', 'max_s', 'samples', 'negative')


def latency_summary(values, name):
    """The ``LatencyStatistics.summary()`` dict that a status's flat ``values`` hold under
    ``name_*``, or None without them (quantiles without samples: None)."""
    if f'{name}_samples' not in values:
        return None
    summary = {key: values.get(f'{name}_{key}') for key in _SUMMARY_KEYS}
    return {key: (None if value == 'None' else value) for key, value in summary.items()}


def abort_ending(reason):
    """The ending of an episode the plant announced ``aborted`` with ``reason``."""
    return 'interrupted' if reason in INTERRUPTING_ABORTS else 'aborted'


def disarm_ending(cause, silent):
    """The ending of an episode during which the controller disarmed.

    Parameters
    ----------
    cause : str
        Its ``disarm_cause`` (``ehas_graph.contract.DISARM_CAUSES``).
    silent : bool
        Whether this client's own record of ``actuator/state`` has a silence of at least the
        controller's ``feedback_timeout`` before the disarm.

    Returns
    -------
    str
        ``'driver_silence'`` for a watchdog disarm that the record confirms (the feedback
        stopped, not just its way to the controller), ``'watchdog_disarm'`` for any other fault
        of the safety core, ``'interrupted'`` for a disarm on request or a stop.
    """
    if cause not in FAULT_CAUSES:
        return 'interrupted'
    return 'driver_silence' if cause == 'watchdog' and silent else 'watchdog_disarm'


def has_silence(state_stamps, start_ns, until_ns, timeout_ns):
    """True if the sorted feedback stamps (ns) leave a gap of at least ``timeout_ns`` within
    ``[start_ns, until_ns]`` (also before the first one or after the last one)."""
    previous = start_ns
    for stamp in state_stamps:
        if stamp > until_ns:
            break
        if stamp >= start_ns:
            if stamp - previous >= timeout_ns:
                return True
            previous = stamp
    return until_ns - previous >= timeout_ns


class NodeStatuses:
    """The newest ``/diagnostics`` statuses of one graph copy's nodes, with their stamps
    (ROS-free: :class:`LoopReports` feeds it from the topic).

    Parameters
    ----------
    namespace_prefix : str
        ``'/'`` or ``'/<namespace>/'``: the statuses of the nodes directly in it are kept.
    depth : int
        Statuses kept per node (a disarm is followed by one status a second).
    """

    def __init__(self, namespace_prefix, depth=50):
        self._prefix = namespace_prefix
        self._controller = f'{namespace_prefix}{CONTROLLER}'
        self._plant = f'{namespace_prefix}{PLANT}'
        self._depth = depth
        #: node name -> deque of (stamp ns, level, message, values), oldest first.
        self.statuses = {}

    def add(self, stamp_ns, name, level, message, values):
        """Keep the status of node ``name`` stamped ``stamp_ns`` if it is in the namespace."""
        if name.startswith(self._prefix) and name.count('/') == self._prefix.count('/'):
            self.statuses.setdefault(name, collections.deque(maxlen=self._depth)).append(
                (stamp_ns, level, message, values))

    def controller_disarm(self, start_ns, end_ns):
        """The controller's first disarmed status stamped within ``[start_ns, end_ns]`` (ns):
        ``(stamp ns, disarm_cause, disarm_reason, feedback_timeout s)``, or None."""
        for stamp, _, _, values in self.statuses.get(self._controller, ()):
            if start_ns <= stamp <= end_ns and str(values.get('armed')) == 'False':
                return (stamp, values.get('disarm_cause'), values.get('disarm_reason'),
                        float(values.get('feedback_timeout', 0.0)))
        return None

    def controller_status_after(self, stamp_ns):
        """The controller's newest status values if stamped at or after ``stamp_ns``, or None."""
        statuses = self.statuses.get(self._controller)
        if statuses and statuses[-1][0] >= stamp_ns:
            return statuses[-1][3]
        return None

    def driver_latency(self):
        """The applied commands' latencies of the newest status of a node in this namespace
        other than the controller and the plant that reports them (a driver; since its
        start-up): ``{'sample_to_apply': ..., 'arrival_to_apply': ...}``, or None."""
        for name, statuses in self.statuses.items():
            if name in (self._controller, self._plant) or not statuses:
                continue
            values = statuses[-1][3]
            found = {key: latency_summary(values, key) for key in APPLIED_LATENCIES}
            if all(found.values()):
                return found
        return None


class LoopReports(NodeStatuses):
    """:class:`NodeStatuses` of a graph client's copy, subscribed to ``/diagnostics``.

    Parameters
    ----------
    client : GraphClient
        Its node gets the subscription; its namespace selects the statuses.
    """

    def __init__(self, client):
        from diagnostic_msgs.msg import DiagnosticArray
        super().__init__(client.full_name(''))
        self._node = client.node
        self._subscription = client.node.create_subscription(
            DiagnosticArray, ROS_DIAGNOSTICS_TOPIC, self._on_diagnostics, qos('diagnostics'))

    def close(self):
        """Destroy the subscription."""
        self._node.destroy_subscription(self._subscription)

    def _on_diagnostics(self, array):
        stamp = array.header.stamp.sec * 1_000_000_000 + array.header.stamp.nanosec
        for name, (level, message, values) in read_statuses(array).items():
            self.add(stamp, name, level, message, values)
