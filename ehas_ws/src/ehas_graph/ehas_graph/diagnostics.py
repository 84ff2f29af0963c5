"""``/diagnostics`` of the graph nodes (diagnostic_msgs/DiagnosticArray, the ROS convention).

Each node publishes one DiagnosticStatus named by its fully qualified name (e.g.
``/rig1/fuzzy_controller``) every :data:`DIAGNOSTICS_PERIOD` seconds: level OK/WARN/ERROR, a
one-line message and its counts as key/value strings (docs/interfaces.md, "Realtime
accounting"). rclpy is imported when these are used.
"""
from ehas_graph import contract
from ehas_graph.contract import qos

#: Seconds between two diagnostics messages of a node.
DIAGNOSTICS_PERIOD = 1.0
#: Level names -> DiagnosticStatus levels.
LEVELS = ('OK', 'WARN', 'ERROR')


class DiagnosticsReporter:
    """Publishes ``report()`` of a node on ``/diagnostics`` every :data:`DIAGNOSTICS_PERIOD`.

    Parameters
    ----------
    node : rclpy.node.Node
    report : callable
        ``report() -> (level, message, values)``: level one of :data:`LEVELS`, message a str,
        values a mapping of key -> number or str.
    """

    def __init__(self, node, report):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        self._node = node
        self._report = report
        self._publisher = node.create_publisher(DiagnosticArray, contract.ROS_DIAGNOSTICS_TOPIC,
                                                qos('diagnostics'))
        node.create_timer(DIAGNOSTICS_PERIOD, self.publish,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self):
        """Publish the node's report now."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        level, message, values = self._report()
        status = DiagnosticStatus(
            level=bytes([LEVELS.index(level)]), name=self._node.get_fully_qualified_name(),
            message=message, hardware_id='',
            values=[KeyValue(key=key, value=str(value)) for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)


def read_statuses(array):
    """``{name: (level, message, {key: value})}`` of a DiagnosticArray; numbers as float/int."""
    def number(text):
        for kind in (int, float):
            try:
                return kind(text)
            except ValueError:
                pass
        return text
    return {status.name: (LEVELS[min(ord(status.level), len(LEVELS) - 1)], status.message,
                          {kv.key: number(kv.value) for kv in status.values})
            for status in array.status}
