"""ROS 2 node ``fuzzy_controller``: the fuzzy PI position controller (thin layer over the core).

Topics, QoS, services, the lockstep protocol and the safety behaviour are specified in
docs/interfaces.md and docs/driver.md. Run with::

    python -m ehas_fuzzy_controller.controller_node --ros-args \
        --params-file ehas_ws/src/ehas_fuzzy_controller/config/fuzzy_controller_node.yaml
"""
import math
import signal
import sys
import time

import rclpy
from rclpy.exceptions import ParameterException
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.node_support import (DEFAULT_BUFFER_CAPACITY, PeriodMonitor,
                                                StampBuffer, joint_value, set_stamp,
                                                spin_lockstep, spin_periodic, stamp_to_ns)
from ehas_fuzzy_controller.safety import (RULE_TABLES, ControllerSettings, FeedbackWatchdog,
                                          SafeFuzzyPI)

TIME_MODES = ('sim', 'realtime')
FEEDBACK_JOINT = 'piston'
COMMAND_JOINT = 'servo_valve'
#: Wall seconds after the last lockstep state during which the node polls instead of waiting.
HOT_WINDOW = 0.05
#: Seconds between repeated (throttled) error messages of the same kind.
THROTTLE = 1.0
#: History of the command publisher (samples; 1 s at 1 kHz).
PUBLISHER_HISTORY = 1000
#: Seconds between timing reports in realtime mode.
TIMING_REPORT_PERIOD = 10.0

# name: (description, unit, from, to); every ControllerSettings field is a parameter.
_PARAMETERS = {
    'error_gain': ('KI: scales the position error into the FIS input E', '1/m', 0.0, 1e6),
    'error_rate_gain': ('KP: scales the error rate into the FIS input dE', 's/m', 0.0, 1e6),
    'output_gain': ('KU: scales the FIS output dU into the command increment', 'V', 0.0, 1e4),
    'output_limit': ('valve command saturation |u| <= output_limit', 'V', 0.0, 1e3),
    'control_rate': ('control rate; the law uses the period 1/control_rate', 'Hz', 1.0, 1e5),
    'rule_table': ("rule base: 'literal' (Table 1 as printed) or 'odd_symmetric'", '', None, None),
    'min_position': ('stroke limit: lowest position; the reference is clamped to it', 'm',
                     -10.0, 10.0),
    'max_position': ('stroke limit: highest position; the reference is clamped to it', 'm',
                     -10.0, 10.0),
    'position_tolerance': ('feedback outside the stroke limits by more than this gives 0 V',
                           'm', 0.0, 1.0),
    'feedback_timeout': ('watchdog (realtime mode): no feedback for this long gives 0 V', 's',
                         1e-4, 60.0),
}
_READ_ONLY = ('control_rate',)


def _descriptor(name, description, unit, low, high, read_only=False):
    text = f'{description} ({unit})' if unit else description
    descriptor = ParameterDescriptor(name=name, description=text, read_only=read_only)
    if low is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high,
                                                              step=0.0)]
    return descriptor


class FuzzyControllerNode(Node):
    """Fuzzy PI position controller node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('fuzzy_controller', **kwargs)
        self.declare_parameter('time_mode', 'sim', ParameterDescriptor(
            description="'sim': lockstep with the plant on sim time; 'realtime': own timer on "
                        "the wall clock", read_only=True, additional_constraints=str(TIME_MODES)))
        defaults = ControllerSettings()
        for name, (description, unit, low, high) in _PARAMETERS.items():
            self.declare_parameter(name, getattr(defaults, name), _descriptor(
                name, description, unit, low, high, read_only=name in _READ_ONLY))
        self.time_mode = self.get_parameter('time_mode').value
        if self.time_mode not in TIME_MODES:
            raise FuzzyControllerError(f'time_mode = {self.time_mode!r} is not allowed; use one '
                                       f'of {list(TIME_MODES)}')
        self.settings = ControllerSettings(
            **{name: self.get_parameter(name).value for name in _PARAMETERS})
        self.law = SafeFuzzyPI(self.settings)
        # The first call of the numba kernel with each rule table compiles or loads it (up to a
        # second); do it now, not in the first control period.
        for rule_table in RULE_TABLES:
            position = self.settings.min_position
            SafeFuzzyPI(self.settings.replace(rule_table=rule_table)).step(position, position)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._command = JointState(name=[COMMAND_JOINT], effort=[0.0])
        # Deep history: a recorder that falls behind catches up instead of losing commands.
        self._command_publisher = self.create_publisher(
            JointState, 'actuator/valve_command',
            QoSProfile(depth=PUBLISHER_HISTORY, reliability=ReliabilityPolicy.RELIABLE))
        self.create_service(Trigger, '~/reset', self._on_reset)
        if self.time_mode == 'sim':
            self._setup_sim()
        else:
            self._setup_realtime()
        self.get_logger().info(
            f'fuzzy controller ready ({self.time_mode} mode, KI={self.settings.error_gain}, '
            f'KP={self.settings.error_rate_gain}, KU={self.settings.output_gain}, '
            f'rule_table={self.settings.rule_table})')

    # --- parameters -------------------------------------------------------------------------

    def _on_set_parameters(self, parameters):
        changes = {p.name: p.value for p in parameters if p.name in _PARAMETERS}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            settings = self.settings.replace(**changes)
        except (FuzzyControllerError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        for name, value in changes.items():
            self.get_logger().info(f'parameter {name}: {getattr(self.settings, name)!r} -> '
                                   f'{value!r} (applies from the next control step)')
        self.settings = settings
        self.law.settings = settings
        return SetParametersResult(successful=True)

    # --- services ---------------------------------------------------------------------------

    def _on_reset(self, request, response):
        self.law.reset()
        if self.time_mode == 'sim':
            self._states.clear()
            self._references.clear()
        response.success = True
        response.message = 'controller state reset (previous error and command forgotten)'
        self.get_logger().info(response.message)
        return response

    # --- publishing -------------------------------------------------------------------------

    def _publish_command(self, stamp_ns, command):
        set_stamp(self._command.header.stamp, stamp_ns)
        self._command.effort[0] = command
        self._command_publisher.publish(self._command)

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
        self._last_state_wall = -HOT_WINDOW
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Transient local: samples the load profile sent before this reader matched still arrive.
        lookahead = QoSProfile(depth=DEFAULT_BUFFER_CAPACITY,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
        state_sub = self.create_subscription(JointState, 'actuator/state', self._on_state_sim,
                                             reliable)
        reference_sub = self.create_subscription(JointState, 'scenario/reference',
                                                 self._on_reference_sim, lookahead)
        self.polled = [(state_sub, self._on_state_sim), (reference_sub, self._on_reference_sim)]

    def is_hot(self):
        """True while lockstep states are flowing (sim mode)."""
        return time.monotonic() - self._last_state_wall < HOT_WINDOW

    def _on_state_sim(self, msg):
        self._last_state_wall = time.monotonic()
        problem = self._states.put(stamp_to_ns(msg.header.stamp),
                                   joint_value(msg.name, msg.position, FEEDBACK_JOINT))
        if problem:
            self.get_logger().warning(f'actuator/state: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        self._serve()

    def _on_reference_sim(self, msg):
        problem = self._references.put(stamp_to_ns(msg.header.stamp),
                                       joint_value(msg.name, msg.position, FEEDBACK_JOINT))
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
            self._publish_command(stamp, command)

    # --- realtime mode: own timer -----------------------------------------------------------

    def _setup_realtime(self):
        best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._feedback = None
        self._reference = None
        self._watchdog = FeedbackWatchdog()
        self._fault = None
        self._monitor = PeriodMonitor(self.settings.control_period)
        self._next_report = time.monotonic() + TIMING_REPORT_PERIOD
        state_sub = self.create_subscription(JointState, 'actuator/state',
                                             self._on_state_realtime, best_effort)
        reference_sub = self.create_subscription(JointState, 'scenario/reference',
                                                 self._on_reference_realtime, best_effort)
        # Drained right before each control tick by spin_periodic (the node's control timer).
        self.polled = [(state_sub, self._on_state_realtime),
                       (reference_sub, self._on_reference_realtime)]

    def _on_state_realtime(self, msg):
        self._watchdog.feed(time.monotonic())
        self._feedback = (stamp_to_ns(msg.header.stamp),
                          joint_value(msg.name, msg.position, FEEDBACK_JOINT))

    def _on_reference_realtime(self, msg):
        self._reference = joint_value(msg.name, msg.position, FEEDBACK_JOINT)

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


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args=None):
    """Run the node until SIGINT/SIGTERM; publish 0 V before exiting."""
    # rclpy's own handlers would shut the context down before 0 V could be published.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    node = None
    status = 0
    try:
        node = FuzzyControllerNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if node.time_mode == 'sim':
            spin_lockstep(executor, node.polled, node.is_hot)
        else:
            spin_periodic(executor, node.settings.control_period, node.polled, node.control_tick)
    except KeyboardInterrupt:
        pass
    except (FuzzyControllerError, ParameterException) as exc:
        print(f'fuzzy_controller: {exc}', file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            try:
                node.publish_safe_command()
                node.get_logger().info('shutdown: 0 V published')
                if node.time_mode == 'realtime':
                    node.report_timing()
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
