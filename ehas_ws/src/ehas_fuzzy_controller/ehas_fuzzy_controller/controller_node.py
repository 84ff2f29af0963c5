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
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.fis import RULE_TABLES
from ehas_fuzzy_controller.fis_io import rules_to_json
from ehas_fuzzy_controller.realtime_loop import RealtimeLoop
from ehas_fuzzy_controller.safety import ControllerSettings, SafeFuzzyPI
from ehas_graph import contract
from ehas_graph.accounting import LatencyStatistics, PeriodMonitor, diagnostic_level
from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT, qos
from ehas_graph.diagnostics import DiagnosticsReporter
from ehas_graph.messages import JointReader, JointStateLayout
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, declare_time_mode, \
    use_sim_time
from ehas_graph.node_help import NodeUsage
from ehas_graph.runtime import apply_scheduling, declare_scheduling, run_node
from ehas_graph.stamps import StampBuffer

FEEDBACK_JOINT = PISTON_JOINT
COMMAND_JOINT = VALVE_JOINT
#: Seconds between repeated (throttled) error messages of the same kind.
THROTTLE = 1.0
#: Longest wait (s) for reliable readers to acknowledge the final 0 V before the node exits.
FINAL_ACK_WAIT = 0.5
#: Seconds between timing reports in realtime mode.
TIMING_REPORT_PERIOD = 10.0

#: Every ControllerSettings field is a parameter (file_rules is read from rules_file).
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
    FieldSpec('rule_table', "rule base: 'literal' (Table 1 as printed) or 'odd_symmetric'; "
              "must stay 'literal' when rules_file is set", choices=tuple(RULE_TABLES)),
    FieldSpec('rules_file', "path of a .fis file (MATLAB, Octave or fuzzylite) whose rule table "
              "replaces rule_table; '' (default): the built-in rule_table. Read-only: read once "
              "at start-up, so the table cannot change under a running cylinder and the start-up "
              "log and /diagnostics name the table every command came from; restart the node to "
              "run another file", read_only=True),
    FieldSpec('min_position', 'stroke limit: lowest position; the reference is clamped to it',
              'm', -10.0, 10.0),
    FieldSpec('max_position', 'stroke limit: highest position; the reference is clamped to it',
              'm', -10.0, 10.0),
    FieldSpec('position_tolerance', 'feedback outside the stroke limits by more than this gives '
              '0 V', 'm', 0.0, 1.0),
    FieldSpec('feedback_timeout', 'watchdog (realtime mode): no fresh feedback for this long '
              'disarms (0 V)', 's', 1e-4, 60.0),
    FieldSpec('arming_ramp_rate', 'realtime mode: speed of the reference from the position '
              'measured at arming to the scenario', 'm/s', 1e-6, 10.0),
)


class FuzzyControllerNode(Node):
    """Fuzzy PI position controller node (see the module docstring).

    The node owns what both time modes share (parameters, the law, the command publisher, the
    reset and arm services); the mode object chosen once at start-up (:data:`CONTROL_MODES`)
    owns the feedback subscriptions, the arming and decides when the law steps.
    """

    def __init__(self, **kwargs):
        super().__init__('fuzzy_controller', **kwargs)
        time_mode = declare_time_mode(
            self, "'sim': lockstep with the plant on sim time; 'realtime': own timer on the wall "
                  "clock", FuzzyControllerError)
        defaults = ControllerSettings()
        self.settings = ControllerSettings(**declare(self, PARAMETERS, {
            spec.name: getattr(defaults, spec.name) for spec in PARAMETERS}))
        # The first call of the numba kernel compiles or loads it (up to a second); do it now,
        # not in the first control period. Every table is a read-only int64 array (one
        # specialisation), the built-in ones because rule_table may change at run time.
        position = self.settings.min_position
        SafeFuzzyPI(self.settings).step(position, position)
        for rule_table in RULE_TABLES:
            SafeFuzzyPI(ControllerSettings(rule_table=rule_table)).step(0.0, 0.0)
        self._binding = SettingsBinding(self, [spec.name for spec in PARAMETERS],
                                        lambda changes: self.settings.replace(**changes),
                                        self._apply_settings,
                                        (FuzzyControllerError, TypeError))

        # Taken raw and published as CDR bytes: rclpy's message conversion would cost more than
        # the fuzzy law (ehas_graph.messages).
        self.command_layout = JointStateLayout([COMMAND_JOINT], (0, 0, 1))
        self.state_reader = JointReader(FEEDBACK_JOINT, 'position', (1, 1, 1))
        self.reference_reader = JointReader(FEEDBACK_JOINT, 'position', (1, 1, 0), 'velocity')
        # Deep history: a recorder that falls behind catches up instead of losing commands.
        self.command_publisher = self.create_publisher(
            JointState, contract.VALVE_COMMAND_TOPIC, qos('recorded'))
        self.create_service(Trigger, contract.RESET_SERVICE, self._on_reset)
        self.create_service(SetBool, contract.ARM_SERVICE, self._on_arm)
        self.create_service(Trigger, contract.RULES_SERVICE, self._on_rules)
        self.scheduling = declare_scheduling(self)
        self.mode = CONTROL_MODES[time_mode](self)
        #: Logged by run_node once the command line is checked (never by a refused node).
        self.ready_message = (
            f'fuzzy controller ready ({time_mode} mode, KI={self.settings.error_gain}, '
            f'KP={self.settings.error_rate_gain}, KU={self.settings.output_gain}, '
            f'rules: {self.settings.rule_base})')

    def _apply_settings(self, settings, changes):
        for name, value in changes.items():
            self.get_logger().info(f'parameter {name}: {getattr(self.settings, name)!r} -> '
                                   f'{value!r} (applies from the next control step)')
        if settings.rule_base != self.settings.rule_base:
            self.get_logger().info(f'rules: {settings.rule_base} from the next control step')
        self.settings = settings
        self.law.settings = settings

    @property
    def law(self):
        """The running :class:`~ehas_fuzzy_controller.safety.SafeFuzzyPI`: the time mode's
        (realtime mode runs the one inside its :class:`RealtimeLoop`)."""
        return self.mode.law

    def _on_reset(self, request, response):
        response.success = True
        response.message = f'controller state reset; {self.mode.reset()}'
        self.get_logger().info(response.message)
        return response

    def _on_rules(self, request, response):
        # The table the law runs now: a client need not (and cannot, from another host or
        # another working directory) read rules_file itself.
        response.success = True
        response.message = rules_to_json(self.settings.rules, self.settings.rule_base)
        return response

    def _on_arm(self, request, response):
        if request.data:
            response.success, response.message = self.mode.arm()
        else:
            self.mode.disarm('disarmed on request', 'request')
            response.success, response.message = True, 'disarmed: 0 V until armed again'
        # Two call sites: rclpy refuses one call site logging at two severities.
        if response.success:
            self.get_logger().info(f'arm request: {response.message}')
        else:
            self.get_logger().warning(f'arm request: {response.message}')
        return response

    def report_disarm(self, reason):
        """Log that ``reason`` disarmed the controller."""
        self.get_logger().error(f'{reason}: disarmed, 0 V until armed again '
                                f'(fuzzy_controller/arm)')

    def publish_command(self, stamp_ns, command):
        """Publish ``command`` (V) stamped ``stamp_ns``."""
        self.command_publisher.publish(self.command_layout.encode(stamp_ns, command))

    def publish_safe_command(self):
        """Disarm, publish 0 V stamped now and wait (bounded) until reliable readers have it."""
        self.mode.disarm('stopped', 'stopped')
        self.publish_command(self.get_clock().now().nanoseconds, 0.0)
        # The wait also keeps the writer alive while the sample is still being sent (rmw
        # publishes asynchronously): with 0.2 s a loaded reader lost the final 0 V once.
        self.command_publisher.wait_for_all_acked(Duration(seconds=FINAL_ACK_WAIT))


class LockstepControl:
    """Sim mode: exactly one step of the law per plant state, from the reference of its stamp.

    Best effort readers (contract.QOS): a lost state or command makes the plant send the state
    again, and a state answered before gets the same bytes again, never a second step of the
    law (its integrator would count the error twice). A reset arms (the plant's simulated
    actuator needs no bumpless start, and the episode stays the ROS-free one bit for bit);
    disarmed, every state is answered with 0 V and no law step.
    """

    time_mode = 'sim'

    def __init__(self, node):
        self.node = node
        use_sim_time(node, True, 'the plant owns time')
        #: The fuzzy PI law this mode steps once per matching state and reference.
        self.law = SafeFuzzyPI(node.settings)
        self.states = StampBuffer()
        self.references = StampBuffer()
        #: CDR bytes of the last command computed; sent again for a re-sent state.
        self.answer = b''
        #: Why the controller is disarmed ('' when armed).
        self.disarm_reason = 'not armed since start-up'
        node.create_subscription(JointState, contract.STATE_TOPIC, self.on_state,
                                 qos('lockstep'), raw=True)
        node.create_subscription(JointState, contract.REFERENCE_TOPIC, self.on_reference,
                                 qos('lookahead'), raw=True)

    def on_state(self, data):
        """actuator/state (CDR bytes): answer it once its reference is there."""
        stamp, position = self.node.state_reader.read(data)
        if stamp == self.states.last_served:
            self.node.command_publisher.publish(self.answer)
            return
        if stamp in self.states:
            return   # re-sent while this state waits for its reference
        problem = self.states.put(stamp, position)
        if problem:
            self.node.get_logger().warning(f'actuator/state: {problem}; dropped',
                                           throttle_duration_sec=THROTTLE)
        self._serve()

    def on_reference(self, data):
        """scenario/reference (CDR bytes): kept until the state of its stamp arrives."""
        problem = self.references.put(*self.node.reference_reader.read(data))
        if problem:
            self.node.get_logger().warning(f'scenario/reference: {problem}; dropped',
                                           throttle_duration_sec=THROTTLE)
        if len(self.states):
            self._serve()

    def _serve(self):
        node = self.node
        while True:
            stamp = self.states.oldest()
            if stamp is None:
                return
            reference = self.references.take(stamp)
            if reference is None:
                return
            position = self.states.take(stamp)
            if self.disarm_reason:
                # No law step: the plant still gets its answer, so the lockstep goes on.
                command = 0.0
                node.get_logger().warning(
                    f'disarmed ({self.disarm_reason}): 0 V; fuzzy_controller/reset or '
                    f'fuzzy_controller/arm arms', throttle_duration_sec=THROTTLE)
            else:
                command, _, fault = self.law.step(reference, position)
                if fault is not None:
                    self.disarm(fault, 'feedback')
                    node.report_disarm(fault)
            self.answer = node.command_layout.encode(stamp, command)
            node.command_publisher.publish(self.answer)

    def reset(self):
        """Forget the law's state, the buffered samples and the last answer (a new episode
        follows) and arm; return what was done."""
        self.law.reset()
        self.states.clear()
        self.references.clear()
        self.answer = b''
        self.disarm_reason = ''
        return 'previous error and command forgotten; armed'

    def arm(self):
        """Arm from a fresh law; return (True, message)."""
        self.law.reset()
        self.disarm_reason = ''
        return True, 'armed (sim mode: no reference ramp)'

    def disarm(self, reason, cause):
        """0 V and no law step from now on until armed; ``cause`` (contract.DISARM_CAUSES) is
        for the realtime mode's diagnostics, which sim mode does not publish."""
        self.disarm_reason = reason
        self.law.reset()

    def shutdown(self):
        """Nothing to report in sim mode."""


class RealtimeControl:
    """Realtime mode: a steady timer runs :class:`RealtimeLoop` (arming, one law step per fresh
    sample, watchdog) on the newest feedback and reference.

    The process goes on SCHED_FIFO / mlockall first where the parameters ask for it and it is
    permitted; the timer's jitter and missed periods are logged every
    :data:`TIMING_REPORT_PERIOD` seconds and the loop's counts go to ``/diagnostics``, with
    the latency from a sample's stamp to the publish of the command the law computed from it
    (since start-up, and since the last reset or arming: the episode), and at once when the
    loop is armed or disarmed (a client ends its episode on a disarm).
    """

    time_mode = 'realtime'

    def __init__(self, node):
        self.node = node
        # Before the executor exists: its threads inherit the policy (ehas_graph.runtime).
        self.scheduling = apply_scheduling(node, node.scheduling)
        self.loop = RealtimeLoop(node.settings)
        #: The loop's law (the node's ``law``: parameter changes reach it).
        self.law = self.loop.law
        #: Sample stamp to command publish, for every law step: since start-up and since the
        #: last reset or arming (an episode).
        self.latency = LatencyStatistics()
        self.episode_latency = LatencyStatistics()
        self.monitor = PeriodMonitor(node.settings.control_period)
        self.missed = 0
        self._reported = (0, 0)
        self._next_report = time.monotonic() + TIMING_REPORT_PERIOD
        node.create_subscription(JointState, contract.STATE_TOPIC, self.on_state,
                                 qos('realtime'), raw=True)
        node.create_subscription(JointState, contract.REFERENCE_TOPIC, self.on_reference,
                                 qos('realtime'), raw=True)
        node.create_timer(node.settings.control_period, self.tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsReporter(node, self.diagnostics)

    def on_state(self, data):
        """actuator/state (CDR bytes): the newest feedback, with its receipt time."""
        reader = self.node.state_reader
        stamp, position = reader.read(data)
        # Only a NaN can mean a missing joint or entry: then say which (slow path, a fault).
        problem = reader.problem(data) if math.isnan(position) else None
        self.loop.feedback(stamp, position, time.monotonic(), problem)

    def on_reference(self, data):
        """scenario/reference (CDR bytes): the newest reference, its stamp and its rate."""
        stamp, reference, rate = self.node.reference_reader.read_both(data)
        self.loop.reference(reference, stamp, rate)

    def tick(self):
        """One control period: at most one law step, on a fresh sample only."""
        node = self.node
        now = time.monotonic()
        self.missed += self.monitor.tick(time.monotonic_ns())
        if now >= self._next_report:
            self.report_timing()
            self._next_report = now + TIMING_REPORT_PERIOD
        counts = self.loop.counts
        law_steps = counts.law_steps
        output = self.loop.tick(now)
        clock = node.get_clock()
        stamp = clock.now().nanoseconds if output.stamp_ns is None else output.stamp_ns
        node.publish_command(stamp, output.command)
        if counts.law_steps != law_steps:
            # Both ends on the ROS clock: the driver's stamp and this publish (docs/driver.md).
            latency = clock.now().nanoseconds - stamp
            self.latency.add(latency)
            self.episode_latency.add(latency)
        if output.fault is not None:
            node.report_disarm(output.fault)
            self._diagnostics.publish()

    def diagnostics(self):
        """Level, message and counts of the loop for ``/diagnostics``."""
        loop, counts = self.loop, self.loop.counts
        periods, missed = counts.periods, self.missed
        window = diagnostic_level(periods - self._reported[0], missed - self._reported[1])
        self._reported = (periods, missed)
        if not loop.armed:
            level = 'ERROR' if loop.faulted else 'WARN'
            message = f'disarmed: {loop.disarm_reason}'
        else:
            level = window
            message = 'armed' + (', reference ramping' if loop.ramping else '')
            if level != 'OK':
                message += ': missed periods above the degraded threshold'
        return level, message, {
            'armed': loop.armed, 'disarm_cause': loop.disarm_cause,
            'disarm_reason': loop.disarm_reason,
            'feedback_timeout': self.node.settings.feedback_timeout,
            'rules': self.node.settings.rule_base,
            'scheduling': self.scheduling,
            'periods': periods, 'missed_periods': missed,
            'law_steps': counts.law_steps, 'late_samples': counts.late_samples,
            'stale_samples': counts.stale_samples, 'disarmed_periods': counts.disarmed_periods,
            'faults': counts.faults, **self.latency.fields('sample_to_command'),
            **self.episode_latency.fields('episode_sample_to_command')}

    def report_timing(self):
        """Log the timer's jitter and missed periods since the last report."""
        monitor = self.monitor
        if monitor.count:
            self.node.get_logger().info(
                f'timing: {monitor.count} periods, interval jitter p99 '
                f'{monitor.jitter_us(0.99):.1f} us, max {monitor.jitter_us(1.0):.1f} us, '
                f'missed periods {monitor.missed}')
        monitor.reset()

    def reset(self):
        """Re-arm an armed loop bumplessly from the newest sample (a disarmed one stays
        disarmed) and start the episode's latency statistics; return what was done."""
        was_armed = self.loop.armed
        armed, message = self.loop.rearm(time.monotonic())
        self.episode_latency.restart()
        if was_armed and not armed:
            self.node.report_disarm(message)
        self._diagnostics.publish()
        return message

    def arm(self):
        """Arm bumplessly from the newest sample and start the episode's latency statistics;
        return (armed, message)."""
        armed, message = self.loop.arm(time.monotonic())
        if armed:
            self.episode_latency.restart()
        self._diagnostics.publish()
        return armed, message

    def disarm(self, reason, cause):
        """0 V from the next period on until armed (``cause``: contract.DISARM_CAUSES)."""
        self.loop.disarm(reason, cause)
        self._diagnostics.publish()

    def shutdown(self):
        """Report the timing of the last window."""
        self.report_timing()


#: time_mode -> the controller's behaviour in it.
CONTROL_MODES = {mode.time_mode: mode for mode in (LockstepControl, RealtimeControl)}


def last_words(node):
    """Shutdown of ``node`` (run_node's ``on_shutdown``): publish 0 V and report the timing."""
    node.publish_safe_command()
    node.get_logger().info('shutdown: 0 V published')
    node.mode.shutdown()


#: What ``fuzzy_controller_node --help`` says besides the parameters.
USAGE = NodeUsage('ehas_fuzzy_controller', 'fuzzy_controller_node',
                  'ehas_fuzzy_controller.controller_node',
                  'the fuzzy PI position controller of the actuator (gains KI, KP, KU; 0 V on '
                  'every stop, arming and watchdog in realtime mode)', 'fuzzy_controller_node',
                  ('docs/interfaces.md', 'docs/controller.md', 'docs/driver.md'))


def main(args=None):
    """Run the node until SIGINT/SIGTERM; publish 0 V before exiting."""
    return run_node('fuzzy_controller', FuzzyControllerNode, (FuzzyControllerError,), last_words,
                    args, USAGE)


if __name__ == '__main__':
    sys.exit(main())
