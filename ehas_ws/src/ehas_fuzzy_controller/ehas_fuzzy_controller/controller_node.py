"""ROS 2 node ``fuzzy_controller``: the fuzzy PI position controller (thin layer over the core).

Topics, QoS, services, the lockstep protocol and the safety behaviour are specified in
docs/interfaces.md and docs/driver.md. Run with::

    python -m ehas_fuzzy_controller.controller_node --ros-args \
        --params-file ehas_ws/src/ehas_fuzzy_controller/config/fuzzy_controller_node.yaml
"""
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.fis import RULE_TABLES
from ehas_fuzzy_controller.node_support import PeriodMonitor
from ehas_fuzzy_controller.safety import ControllerSettings, FeedbackWatchdog, SafeFuzzyPI
from ehas_graph import contract
from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT, qos
from ehas_graph.messages import JointReader, JointStateLayout
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, declare_time_mode
from ehas_graph.runtime import run_node
from ehas_graph.stamps import StampBuffer

FEEDBACK_JOINT = PISTON_JOINT
COMMAND_JOINT = VALVE_JOINT
#: Seconds between repeated (throttled) error messages of the same kind.
THROTTLE = 1.0
#: Seconds between timing reports in realtime mode.
TIMING_REPORT_PERIOD = 10.0

#: Every ControllerSettings field is a parameter.
PARAMETERS = (
    FieldSpec('error_gain', 'KI: scales the position error into the FIS input E', '1/m',
              0.0, 1e6),
    FieldSpec('error_rate_gain', 'KP: scales the error rate into the FIS input dE', 's/m',
              0.0, 1e6),
    FieldSpec('output_gain', 'KU: scales the FIS output dU into the command increment', 'V',
              0.0, 1e4),
    FieldSpec('output_limit', 'valve command saturation |u| <= output_limit', 'V', 0.0, 1e3),
    FieldSpec('control_rate', 'control rate; the law uses the period 1/control_rate', 'Hz',
              1.0, 1e5, read_only=True),
    FieldSpec('rule_table', "rule base: 'literal' (Table 1 as printed) or 'odd_symmetric'",
              choices=tuple(RULE_TABLES)),
    FieldSpec('min_position', 'stroke limit: lowest position; the reference is clamped to it',
              'm', -10.0, 10.0),
    FieldSpec('max_position', 'stroke limit: highest position; the reference is clamped to it',
              'm', -10.0, 10.0),
    FieldSpec('position_tolerance', 'feedback outside the stroke limits by more than this gives '
              '0 V', 'm', 0.0, 1.0),
    FieldSpec('feedback_timeout', 'watchdog (realtime mode): no feedback for this long gives 0 V',
              's', 1e-4, 60.0),
)


class FuzzyControllerNode(Node):
    """Fuzzy PI position controller node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('fuzzy_controller', **kwargs)
        self.time_mode = declare_time_mode(
            self, "'sim': lockstep with the plant on sim time; 'realtime': own timer on the wall "
                  "clock", FuzzyControllerError)
        defaults = ControllerSettings()
        self.settings = ControllerSettings(**declare(self, PARAMETERS, {
            spec.name: getattr(defaults, spec.name) for spec in PARAMETERS}))
        self.law = SafeFuzzyPI(self.settings)
        # The first call of the numba kernel with each rule table compiles or loads it (up to a
        # second); do it now, not in the first control period.
        for rule_table in RULE_TABLES:
            position = self.settings.min_position
            SafeFuzzyPI(self.settings.replace(rule_table=rule_table)).step(position, position)
        self._binding = SettingsBinding(self, [spec.name for spec in PARAMETERS],
                                        lambda changes: self.settings.replace(**changes),
                                        self._apply_settings,
                                        (FuzzyControllerError, TypeError))

        # Taken raw and published as CDR bytes: rclpy's message conversion would cost more than
        # the fuzzy law (ehas_graph.messages).
        self._command_layout = JointStateLayout([COMMAND_JOINT], (0, 0, 1))
        self._state_reader = JointReader(FEEDBACK_JOINT, 'position', (1, 1, 1))
        self._reference_reader = JointReader(FEEDBACK_JOINT, 'position', (1, 1, 0))
        # Deep history: a recorder that falls behind catches up instead of losing commands.
        self._command_publisher = self.create_publisher(
            JointState, contract.VALVE_COMMAND_TOPIC, qos('recorded'))
        self.create_service(Trigger, contract.RESET_SERVICE, self._on_reset)
        if self.time_mode == 'sim':
            self._setup_sim()
        else:
            self._setup_realtime()
        self.get_logger().info(
            f'fuzzy controller ready ({self.time_mode} mode, KI={self.settings.error_gain}, '
            f'KP={self.settings.error_rate_gain}, KU={self.settings.output_gain}, '
            f'rule_table={self.settings.rule_table})')

    # --- parameters -------------------------------------------------------------------------

    def _apply_settings(self, settings, changes):
        for name, value in changes.items():
            self.get_logger().info(f'parameter {name}: {getattr(self.settings, name)!r} -> '
                                   f'{value!r} (applies from the next control step)')
        self.settings = settings
        self.law.settings = settings

    # --- services ---------------------------------------------------------------------------

    def _on_reset(self, request, response):
        self.law.reset()
        if self.time_mode == 'sim':
            self._states.clear()
            self._references.clear()
            self._answer = b''
        response.success = True
        response.message = 'controller state reset (previous error and command forgotten)'
        self.get_logger().info(response.message)
        return response

    # --- publishing -------------------------------------------------------------------------

    def _publish_command(self, stamp_ns, command):
        self._command_publisher.publish(self._command_layout.encode(stamp_ns, command))

    def publish_safe_command(self):
        """Publish 0 V stamped now and wait (bounded) until reliable readers have it."""
        self._publish_command(self.get_clock().now().nanoseconds, 0.0)
        self._command_publisher.wait_for_all_acked(Duration(seconds=0.5))

    # --- sim mode: lockstep -----------------------------------------------------------------

    def _setup_sim(self):
        if not self.get_parameter('use_sim_time').value:
            self.get_logger().info('sim mode: switching use_sim_time on (the plant owns time)')
            self.set_parameters([Parameter('use_sim_time', value=True)])
        self._states = StampBuffer()
        self._references = StampBuffer()
        #: CDR bytes of the last command computed; sent again for a re-sent state.
        self._answer = b''
        # Best effort (contract.QOS): a lost state or command makes the plant send the state
        # again, and a state answered before gets the same bytes again, never a second step of
        # the law (its integrator would count the error twice).
        self.create_subscription(JointState, contract.STATE_TOPIC, self._on_state_sim,
                                 qos('lockstep'), raw=True)
        self.create_subscription(JointState, contract.REFERENCE_TOPIC, self._on_reference_sim,
                                 qos('lookahead'), raw=True)

    def _on_state_sim(self, data):
        stamp, position = self._state_reader.read(data)
        if stamp == self._states.last_served:
            self._command_publisher.publish(self._answer)
            return
        if stamp in self._states:
            return   # re-sent while this state waits for its reference
        problem = self._states.put(stamp, position)
        if problem:
            self.get_logger().warning(f'actuator/state: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        self._serve()

    def _on_reference_sim(self, data):
        problem = self._references.put(*self._reference_reader.read(data))
        if problem:
            self.get_logger().warning(f'scenario/reference: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        if len(self._states):
            self._serve()

    def _serve(self):
        # One command per state, from the reference with exactly the state's stamp.
        while True:
            stamp = self._states.oldest()
            if stamp is None:
                return
            reference = self._references.take(stamp)
            if reference is None:
                return
            position = self._states.take(stamp)
            command, _, fault = self.law.step(reference, position)
            if fault is not None:
                self.get_logger().error(f'{fault}: 0 V', throttle_duration_sec=THROTTLE)
            self._answer = self._command_layout.encode(stamp, command)
            self._command_publisher.publish(self._answer)

    # --- realtime mode: own timer -----------------------------------------------------------

    def _setup_realtime(self):
        self._feedback = None
        self._reference = None
        self._watchdog = FeedbackWatchdog()
        self._fault = None
        self._monitor = PeriodMonitor(self.settings.control_period)
        self._next_report = time.monotonic() + TIMING_REPORT_PERIOD
        self.create_subscription(JointState, contract.STATE_TOPIC, self._on_state_realtime,
                                 qos('realtime'), raw=True)
        self.create_subscription(JointState, contract.REFERENCE_TOPIC,
                                 self._on_reference_realtime, qos('realtime'), raw=True)
        self.create_timer(self.settings.control_period, self.control_tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_state_realtime(self, data):
        self._watchdog.feed(time.monotonic())
        self._feedback = self._state_reader.read(data)

    def _on_reference_realtime(self, data):
        self._reference = self._reference_reader.read(data)[1]

    def control_tick(self):
        """One realtime control period: newest feedback and reference -> one command."""
        now = time.monotonic()
        self._monitor.tick(time.monotonic_ns())
        if now >= self._next_report:
            self.report_timing()
            self._next_report = now + TIMING_REPORT_PERIOD
        if self._watchdog.expired(now, self.settings.feedback_timeout):
            silence = self._watchdog.silence(now)
            fault = ('no feedback on actuator/state yet' if math.isinf(silence) else
                     f'no feedback on actuator/state for {silence:.3f} s '
                     f'(feedback_timeout {self.settings.feedback_timeout} s)')
            command = self.law.hold()
            stamp = self.get_clock().now().nanoseconds
        elif self._reference is None:
            fault = 'no reference on scenario/reference yet'
            command = self.law.hold()
            stamp = self._feedback[0]
        else:
            stamp, position = self._feedback
            command, _, fault = self.law.step(self._reference, position)
        if fault is not None:
            self.get_logger().error(f'{fault}: 0 V', throttle_duration_sec=THROTTLE)
        elif self._fault is not None:
            self.get_logger().info(f'control resumed after: {self._fault}')
        self._fault = fault
        self._publish_command(stamp, command)

    def report_timing(self):
        """Log the control timer's jitter and missed periods since the last report (realtime)."""
        monitor = self._monitor
        if monitor.count:
            self.get_logger().info(
                f'timing: {monitor.count} periods, interval jitter p99 '
                f'{monitor.jitter_us(0.99):.1f} us, max {monitor.jitter_us(1.0):.1f} us, '
                f'missed periods {monitor.missed}')
        monitor.reset()


def _shutdown(node):
    node.publish_safe_command()
    node.get_logger().info('shutdown: 0 V published')
    if node.time_mode == 'realtime':
        node.report_timing()


def main(args=None):
    """Run the node until SIGINT/SIGTERM; publish 0 V before exiting."""
    return run_node('fuzzy_controller', FuzzyControllerNode, (FuzzyControllerError,), _shutdown,
                    args)


if __name__ == '__main__':
    sys.exit(main())
