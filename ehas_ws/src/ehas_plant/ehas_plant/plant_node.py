"""ROS 2 node ``plant``: the electro-hydraulic actuator simulation (thin layer over the model).

Sim mode: the node owns time. It publishes ``/clock`` and steps the model in deterministic
lockstep with the controller (one control period per matching command and load). Realtime mode:
a wall timer integrates the model by the elapsed time with the latest command and load. Topics,
QoS, services, episodes and the lockstep protocol are in docs/interfaces.md. Run with::

    python -m ehas_plant.plant_node --ros-args \
        --params-file ehas_ws/src/ehas_plant/config/plant_node.yaml
"""
import math
import sys
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ehas_graph import contract
from ehas_graph.accounting import CommandLatency, LoopAccount
from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT, qos
from ehas_graph.diagnostics import DiagnosticsReporter
from ehas_graph.messages import JointReader, JointStateLayout, WrenchStampedLayout, encode_clock, \
    read_force_x
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, declare_time_mode, \
    use_sim_time
from ehas_graph.node_help import NodeUsage
from ehas_graph.runtime import apply_scheduling, declare_scheduling, run_node
from ehas_graph.stamps import ns_to_seconds, seconds_to_ns
from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.node_support import LockstepEpisode, SimulationSettings, check_initial_position, \
    check_loop_delay
from ehas_plant.parameters import PlantParameters

STATE_JOINT = PISTON_JOINT
COMMAND_JOINT = VALVE_JOINT
#: Diagnostics names (docs/architecture.md topic contract) and where each value comes from.
DIAGNOSTICS = (('chamber1_pressure', 'state', model.CHAMBER1_PRESSURE),
               ('chamber2_pressure', 'state', model.CHAMBER2_PRESSURE),
               ('load_pressure', 'outputs', model.LOAD_PRESSURE),
               ('internal_leakage_flow', 'outputs', model.INTERNAL_LEAKAGE_FLOW),
               ('friction_force', 'outputs', model.FRICTION_FORCE),
               ('spool_position', 'outputs', model.EFFECTIVE_SPOOL_POSITION))
#: Realtime mode: what the tick before the state integrated, after the DIAGNOSTICS (so that
#: older readers find theirs where they were): the tick's step number (``steps`` of
#: episode/status: a gap in a log's numbers is a lost message, while a missed period is a longer
#: tick), the wall time it integrated (s), its RK4 substeps, and the command (V) and load (N) it
#: held. A replay that steps the model with them sees the input this plant saw
#: (docs/identification.md).
TICK_DIAGNOSTICS = ('tick', 'tick_duration', 'tick_substeps', 'applied_command', 'applied_load')
#: Realtime mode: a gap longer than this many periods (a stalled process) is integrated as this
#: many periods, so one late timer cannot make the explicit integration unstable.
MAX_REALTIME_GAP_PERIODS = 10
THROTTLE = 1.0
#: SimulationSettings fields as parameters (the physical ones come from PlantParameters.specs()).
SIMULATION_PARAMETERS = (
    FieldSpec('control_period', 'control period T: one lockstep step (sim) or the integration '
              'timer period (realtime)', 's', 1e-5, 1.0, read_only=True),
    FieldSpec('n_substeps', 'RK4 substeps per control period', '', 1, 1000, read_only=True),
    FieldSpec('initial_position', 'position the plant is reset to, at rest (applies at the next '
              'reset)', 'm', 0.0, 10.0),
    FieldSpec('episode_duration', 'episode length (applies at the next reset)', 's', 1e-3, 1e5),
    FieldSpec('diagnostics_decimation', 'publish actuator/diagnostics every this many steps; 0 '
              'never', '', 0, 1000000),
    FieldSpec('clock_decimation', 'sim mode: publish /clock every this many steps (and at every '
              'episode start and end)', '', 1, 1000000),
    FieldSpec('lockstep_timeout', 'sim mode: wall time to wait for a matching command or load '
              'before the episode is aborted', 's', 1e-3, 3600.0),
    FieldSpec('state_retransmit_interval', 'sim mode: wall time without the current step\'s '
              'command after which its state is sent again (the lockstep readers are best '
              'effort)', 's', 1e-3, 3600.0),
)
_SIMULATION_NAMES = tuple(spec.name for spec in SIMULATION_PARAMETERS)


#: The simulated cylinder stays at normal priority by default, unlike the controller and a
#: driver: with the plant at SCHED_FIFO 50 beside the controller at SCHED_FIFO 50 the realtime
#: ITAE at X0 235e-5 m was 2.2-2.6 times that with the plant at normal priority (idle machine,
#: 10 alternating 20 s episodes each; docs/performance-log.md, 2026-12-22; why is not
#: established). A rig has no simulated plant to schedule.
SIMULATOR_SCHEDULING = {'realtime_priority': 0, 'lock_memory': False}


def _is_finite(state):
    # NaN and inf propagate through the sum: a third of np.all(np.isfinite()).
    return math.isfinite(state.sum())


class PlantNode(Node):
    """Actuator simulation node (see the module docstring).

    The node owns what both time modes share (parameters, the model state, the state,
    diagnostics and status publishers, the reset and start services); the mode object chosen
    once at start-up (:data:`SIMULATION_MODES`) owns the command and load subscriptions and
    decides when the model advances.
    """

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        time_mode = declare_time_mode(
            self, "'sim': owns time, lockstep with the controller; 'realtime': integrates on the "
                  "wall clock", PlantError)
        self._specs = PlantParameters.specs()
        physical = declare(self, self._specs.values(), {
            spec.name: spec.default if spec.choices else float(spec.default)
            for spec in self._specs.values()})
        defaults = SimulationSettings()
        simulation = declare(self, SIMULATION_PARAMETERS,
                             {name: getattr(defaults, name) for name in _SIMULATION_NAMES})
        self.parameters = PlantParameters(**physical)
        self.settings = SimulationSettings(**simulation)
        check_initial_position(self.settings.initial_position, self.parameters)
        check_loop_delay(time_mode, self.parameters)
        self.pvec = self.parameters.to_vector()
        self._binding = SettingsBinding(self, (*self._specs, *_SIMULATION_NAMES),
                                        self._validate_parameters, self._apply_parameters,
                                        (PlantError, ParameterException))

        self.state = model.initial_state(self.pvec, self.settings.initial_position)
        self._outputs = np.zeros(model.N_OUTPUTS)
        self._warm_up()
        # Deep history: a recorder that falls behind (a bag, a tuner client) catches up instead of
        # losing samples; the lockstep itself never has more than one state in flight.
        self.state_publisher = self.create_publisher(JointState, contract.STATE_TOPIC,
                                                     qos('recorded'))
        self._diagnostics_publisher = self.create_publisher(
            JointState, contract.DIAGNOSTICS_TOPIC, qos('recorded'))
        self._status_publisher = self.create_publisher(String, contract.STATUS_TOPIC,
                                                       qos('status'))
        # Taken raw and published as CDR bytes: rclpy's message conversion would cost more than
        # the model's whole control period (ehas_graph.messages).
        self._state_layout = JointStateLayout([STATE_JOINT], (1, 1, 1))
        names = [name for name, _, _ in DIAGNOSTICS] + list(
            TICK_DIAGNOSTICS if time_mode == 'realtime' else ())
        self._diagnostics_layout = JointStateLayout(names, (len(names), 0, 0))
        self.command_reader = JointReader(COMMAND_JOINT, 'effort', (0, 0, 1))
        self.load_layout = WrenchStampedLayout(STATE_JOINT)
        self.create_service(Trigger, contract.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, contract.START_EPISODE_SERVICE, self._on_start_episode)
        self.episode_number = 0
        self.running = False
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        # Declared in both modes (one parameter file for both); applied in realtime mode.
        self.scheduling = declare_scheduling(self, SIMULATOR_SCHEDULING)
        self.mode = SIMULATION_MODES[time_mode](self)
        #: Logged by run_node once the command line is checked (never by a refused node).
        self.ready_message = (
            f'plant ready ({time_mode} mode, X0 = {self.parameters.leakage_opening} m, '
            f'T = {self.settings.control_period} s, {self.settings.n_substeps} substeps)')

    def _warm_up(self):
        # The first call of a numba kernel loads it from the cache; do it before any episode.
        scratch = self.state.copy()
        model.advance(scratch, self.pvec, 0.0, 0.0, self.settings.control_period, 1)
        model.outputs(scratch, self.pvec, 0.0, 0.0, self._outputs)

    # --- parameters -------------------------------------------------------------------------

    def _validate_parameters(self, changes):
        physical = {name: value for name, value in changes.items() if name in self._specs}
        simulation = {name: value for name, value in changes.items() if name not in self._specs}
        parameters = self.parameters.replace(**physical)
        settings = self.settings.replace(**simulation)
        check_initial_position(settings.initial_position, parameters)
        check_loop_delay(self.mode.time_mode, parameters)
        return parameters, settings, parameters.to_vector()

    def _apply_parameters(self, configuration, changes):
        for name, value in changes.items():
            owner = self.parameters if name in self._specs else self.settings
            when = ('the next reset' if name in ('initial_position', 'episode_duration',
                                                 'loop_delay')
                    else 'the next control step')
            self.get_logger().info(f'parameter {name}: {getattr(owner, name)!r} -> {value!r} '
                                   f'(applies from {when})')
        self.parameters, self.settings, self.pvec = configuration

    # --- episodes ---------------------------------------------------------------------------

    def _on_reset(self, request, response):
        if self.running:
            self.abort('reset')
        self.episode_number += 1
        self.restore_initial_state()
        self.mode.reset()
        self.publish_status('ready')
        response.success = True
        response.message = (f'episode {self.episode_number} ready at position '
                            f'{self.settings.initial_position} m')
        return response

    def _on_start_episode(self, request, response):
        problem = (f'episode {self.episode_number} is running; reset first' if self.running
                   else self.mode.start())
        response.success = problem is None
        response.message = problem or f'episode {self.episode_number} started'
        return response

    # The episode's lifecycle (running, the state array it integrates) is the node's: the time
    # modes report what happened through these methods and never set the node's fields.

    def begin_episode(self):
        """The mode started the prepared episode: publish status ``started``."""
        self.running = True
        self.publish_status('started')

    def complete_episode(self):
        """The mode ran the episode to its end: publish status ``completed``."""
        self.running = False
        self.publish_status('completed')

    def restore_initial_state(self):
        """Put the plant back at its reset state (after a non-finite state)."""
        self.state = model.initial_state(self.pvec, self.settings.initial_position)

    def abort(self, reason):
        """Stop the running episode and publish status ``aborted`` with ``reason``."""
        self.running = False
        progress = self.mode.progress()
        self.mode.abort()
        self.publish_status('aborted', reason, progress)

    # --- publishing -------------------------------------------------------------------------

    def publish_status(self, status, reason='', progress=None):
        """Publish the episode status ``status`` (contract.encode_status) and log it.

        ``progress``: the mode's progress fields, taken now if None.
        """
        progress = self.mode.progress() if progress is None else progress
        self._status_publisher.publish(String(data=contract.encode_status(
            episode=self.episode_number, status=status, mode=self.mode.time_mode,
            control_period=self.settings.control_period, reason=reason, **progress)))
        text = f'episode {self.episode_number} {status}: {progress["steps"]} steps'
        if status == 'aborted':
            self.get_logger().warning(f'{text} ({reason})')
        else:
            self.get_logger().info(text)

    def publish_state(self, stamp_ns, step, command, load, tick=()):
        """Publish the state (and every ``diagnostics_decimation``-th step the diagnostics).

        ``tick``: realtime mode, the :data:`TICK_DIAGNOSTICS` values of this step.

        Returns
        -------
        bytes
            The state message (CDR), for a re-send that must be the same message.
        """
        state = self.state
        outputs = self._outputs
        model.outputs(state, self.pvec, command, load, outputs)
        data = self._state_layout.encode(stamp_ns, state[model.POSITION], state[model.VELOCITY],
                                         outputs[model.HYDRAULIC_FORCE])
        self.state_publisher.publish(data)
        decimation = self.settings.diagnostics_decimation
        if decimation and step % decimation == 0:
            self._diagnostics_publisher.publish(self._diagnostics_layout.encode(
                stamp_ns, *[(state if source == 'state' else outputs)[index]
                            for _, source, index in DIAGNOSTICS], *tick))
        return data


class LockstepSimulation:
    """Sim mode: the node owns time and steps the model once per matching command and load.

    Best effort readers (contract.QOS): a lost state or command is recovered by sending the
    state again (:meth:`check_lockstep`). Transient local lookahead: load samples the load
    profile sent before this reader matched still arrive.
    """

    time_mode = 'sim'

    def __init__(self, node):
        self.node = node
        use_sim_time(node, False, 'this node is the clock')
        self.episode = None
        self._next_start_ns = 0
        self._progress_wall = 0.0
        self._first_state_pending = False
        self._state_bytes = b''
        self._state_sent_wall = 0.0
        self._clock_publisher = node.create_publisher(ClockMsg, contract.CLOCK_TOPIC,
                                                      qos('clock'))
        command_sub = node.create_subscription(JointState, contract.VALVE_COMMAND_TOPIC,
                                               self.on_command, qos('lockstep'), raw=True)
        load_sub = node.create_subscription(WrenchStamped, contract.LOAD_TOPIC, self.on_load,
                                            qos('lookahead'), raw=True)
        self._peers = (
            (node.state_publisher.get_subscription_count, 'subscriber of actuator/state'),
            (command_sub.get_publisher_count, 'publisher of actuator/valve_command'),
            (load_sub.get_publisher_count, 'publisher of scenario/load'))
        node.create_timer(0.01, self.check_lockstep, clock=node.steady_clock)
        self._publish_clock(0)

    def _publish_clock(self, stamp_ns):
        self._clock_publisher.publish(encode_clock(stamp_ns))

    def progress(self):
        """Status fields of the current episode."""
        episode = self.episode
        return dict(steps=episode.step, steps_total=episode.steps_total,
                    sim_time=episode.step * episode.control_period,
                    start_time_ns=episode.start_time_ns, duration=episode.duration,
                    retransmissions=episode.retransmissions,
                    repeated_commands=episode.repeated_commands,
                    # One step per command by construction: nothing is missed or late.
                    missed_periods=0, late_samples=0, latency=None)

    def reset(self):
        """Prepare the next episode at the node's reset state, after the last one in sim time."""
        node = self.node
        self.episode = LockstepEpisode(node.episode_number, node.state, self._next_start_ns,
                                       node.settings, node.pvec)
        self._publish_clock(self.episode.start_time_ns)

    def start(self):
        """Start the prepared episode; return None, or why it cannot start."""
        if self.episode is None or self.episode.step != 0:
            return 'no episode is ready; call reset first'
        self._progress_wall = time.monotonic()
        self._first_state_pending = True
        self.node.begin_episode()
        self._publish_first_state()
        return None

    def abort(self):
        """Sim time jumps past every stamp the episode could have used, so nothing in flight can
        ever match a step of the next episode."""
        self._next_start_ns = self.episode.end_time_ns
        self._publish_clock(self._next_start_ns)
        self.episode = None

    def on_command(self, data):
        """actuator/valve_command (CDR bytes): file it and advance as far as possible."""
        node = self.node
        stamp_ns, command = node.command_reader.read(data)
        episode = self.episode
        if episode is None or not node.running:
            if episode is not None and episode.repeats_applied_command(stamp_ns, command):
                return   # the answer to a state re-sent just before the last step
            # E.g. the controller's 0 V on shutdown: nothing to integrate between episodes.
            node.get_logger().info('actuator/valve_command outside an episode; ignored',
                                   throttle_duration_sec=THROTTLE)
            return
        if not math.isfinite(command):
            node.abort(f'valve command {command!r} V (joint {COMMAND_JOINT!r} effort) is not '
                       f'finite')
            return
        problem = episode.put_command(stamp_ns, command)
        if problem:
            node.get_logger().warning(f'actuator/valve_command: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        self._advance()

    def on_load(self, data):
        """scenario/load (CDR bytes): file it and advance as far as possible."""
        node = self.node
        if self.episode is None or self.episode.done:
            return
        stamp_ns, load = read_force_x(data, node.load_layout)
        if not math.isfinite(load):
            node.get_logger().error(f'scenario/load: force.x = {load!r} N is not finite; '
                                    f'dropped', throttle_duration_sec=THROTTLE)
            return
        problem = self.episode.loads.put(stamp_ns, load)
        if problem:
            node.get_logger().warning(f'scenario/load: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        if node.running:
            self._advance()

    def _advance(self):
        node = self.node
        episode = self.episode
        while episode.try_advance(node.pvec):
            self._progress_wall = time.monotonic()
            if not _is_finite(node.state):
                node.abort(f'the plant state became non-finite at step {episode.step}')
                return
            if episode.done:
                self._next_start_ns = episode.end_time_ns
                self._publish_clock(episode.end_time_ns)
                node.complete_episode()
                return
            if episode.step % node.settings.clock_decimation == 0:
                self._publish_clock(episode.stamp)
            self._state_bytes = node.publish_state(episode.stamp, episode.step,
                                                   episode.applied_command, episode.last_load)

    def _absent_peers(self):
        return [what for count, what in self._peers if count() == 0]

    def _publish_first_state(self):
        # A reliable volatile sample sent before its reader is matched is lost, so step 0 waits
        # until the controller and the load profile are connected.
        if self._absent_peers():
            return
        self._first_state_pending = False
        self._state_sent_wall = time.monotonic()
        self._state_bytes = self.node.publish_state(self.episode.stamp, 0, 0.0, 0.0)

    def check_lockstep(self):
        """Steady timer: first state once connected, lockstep timeout, state re-send."""
        node = self.node
        if not node.running:
            return
        if self._first_state_pending:
            self._publish_first_state()
        now = time.monotonic()
        timeout = node.settings.lockstep_timeout
        if now - self._progress_wall > timeout:
            if self._first_state_pending:
                missing = 'connection: no ' + ', no '.join(self._absent_peers())
            else:
                missing = self.episode.missing()
            node.abort(f'no {missing} within lockstep_timeout = {timeout} s')
            return
        episode = self.episode
        interval = node.settings.state_retransmit_interval
        if (not self._first_state_pending and episode.stamp not in episode.commands
                and now - max(self._progress_wall, self._state_sent_wall) >= interval):
            # Lost on the way (either direction) or just late: the controller answers a state it
            # has answered before with the same command, so a re-send is always safe.
            node.state_publisher.publish(self._state_bytes)
            self._state_sent_wall = now
            episode.retransmissions += 1
            node.get_logger().info(
                f'no actuator/valve_command stamped {episode.stamp} ns (step {episode.step}) '
                f'within state_retransmit_interval = {interval} s; state sent again '
                f'({episode.retransmissions} this episode)', throttle_duration_sec=THROTTLE)


class RealtimeSimulation:
    """Realtime mode: a steady timer integrates the elapsed wall time with the newest command and
    load and publishes the state; an episode is a time window on the wall clock.

    The loop's latency is measured where a command takes effect: the first tick that integrates
    with a new command applies it, and that tick is the end of both latencies, from the stamp of
    the sample the command answers (the whole loop: sampling, transport both ways, the
    controller's timer phase; on the ROS clock) and from the command's arrival (this timer's
    phase; monotonic clock).
    """

    time_mode = 'realtime'

    def __init__(self, node):
        self.node = node
        # Before the executor exists: its threads inherit the policy (ehas_graph.runtime).
        self.scheduling = apply_scheduling(node, node.scheduling)
        self._command = 0.0
        self._load = 0.0
        self._start_ns = None
        self._now_ns = 0
        self._steps = 0
        self._last_tick = None
        #: Periods, missed periods and periods without a new command (late samples).
        self.account = LoopAccount(node.settings.control_period)
        self._new_command = False
        #: The commands' latencies to their application: since start-up, in this episode.
        self.latency = (CommandLatency(), CommandLatency())
        node.create_subscription(JointState, contract.VALVE_COMMAND_TOPIC, self.on_command,
                                 qos('realtime'), raw=True)
        node.create_subscription(WrenchStamped, contract.LOAD_TOPIC, self.on_load,
                                 qos('realtime'), raw=True)
        node.create_timer(node.settings.control_period, self.tick, clock=node.steady_clock)
        self._diagnostics = DiagnosticsReporter(node, self.diagnostics)

    def progress(self):
        """Status fields of the current episode window: the periods really integrated."""
        settings = self.node.settings
        start = self._start_ns
        count = self.account.episode
        return dict(steps=self._steps, steps_total=settings.steps,
                    sim_time=0.0 if start is None else ns_to_seconds(self._now_ns - start),
                    start_time_ns=start, duration=settings.episode_duration,
                    retransmissions=0, repeated_commands=0,
                    missed_periods=count.missed_periods, late_samples=count.late_samples,
                    latency=self.latency[1].summary())

    def diagnostics(self):
        """Level, message and counts since start-up for ``/diagnostics``."""
        level = self.account.level()
        message = 'integrating' + ('' if level == 'OK' else
                                   ': missed periods above the degraded threshold')
        return level, message, {**self.account.total.fields(), 'scheduling': self.scheduling,
                                **self.latency[0].fields()}

    def reset(self):
        """Forget the last episode window."""
        self._start_ns = None
        self._steps = 0

    def start(self):
        """Start the episode window now; return None, or why it cannot start."""
        if self._start_ns is not None:
            return 'this episode has already run; call reset first'
        self._start_ns = self._now_ns = self.node.get_clock().now().nanoseconds
        self._steps = 0
        self.account.episode.restart()
        self.latency[1].restart()
        self.node.begin_episode()
        return None

    def abort(self):
        """Nothing to undo: the window just ends."""

    def on_command(self, data):
        """actuator/valve_command (CDR bytes): the newest finite command is held."""
        stamp_ns, command = self.node.command_reader.read(data)
        if math.isfinite(command):
            self._command = command
            self._new_command = True
            arrival_ns = time.monotonic_ns()
            for latency in self.latency:
                latency.received(stamp_ns, arrival_ns)
        else:
            self.node.get_logger().error(f'actuator/valve_command: {command!r} V is not finite; '
                                         f'holding {self._command} V',
                                         throttle_duration_sec=THROTTLE)

    def on_load(self, data):
        """scenario/load (CDR bytes): the newest finite load is held."""
        _, load = read_force_x(data, self.node.load_layout)
        if math.isfinite(load):
            self._load = load

    def tick(self):
        """Integrate the elapsed wall time with the newest command and load; publish the state."""
        node = self.node
        tick_ns = time.monotonic_ns()
        tick = tick_ns * 1e-9
        period = node.settings.control_period
        # Taken once: the values integrated are the values published with the state.
        command, load = self._command, self._load
        elapsed, substeps = 0.0, 0
        if self._last_tick is not None:
            elapsed = min(tick - self._last_tick, MAX_REALTIME_GAP_PERIODS * period)
            substeps = max(1, math.ceil(node.settings.n_substeps * elapsed / period - 1e-9))
            model.advance(node.state, node.pvec, command, load, elapsed, substeps)
        self._last_tick = tick
        self.account.tick(tick_ns, late=not self._new_command)
        now_ns = node.get_clock().now().nanoseconds
        self._new_command = False
        for latency in self.latency:
            latency.applied(now_ns, tick_ns)
        self._steps += 1
        node.publish_state(now_ns, self._steps, command, load,
                           (self._steps, elapsed, substeps, command, load))
        if not _is_finite(node.state):
            node.get_logger().error('the plant state became non-finite; reset to the initial '
                                    'state', throttle_duration_sec=THROTTLE)
            node.restore_initial_state()
            if node.running:
                node.abort('the plant state became non-finite')
            return
        if node.running:
            self._now_ns = now_ns
            if now_ns - self._start_ns >= seconds_to_ns(node.settings.episode_duration):
                node.complete_episode()


#: time_mode -> the plant's behaviour in it.
SIMULATION_MODES = {mode.time_mode: mode for mode in (LockstepSimulation, RealtimeSimulation)}


def last_words(node):
    """Shutdown of ``node`` (run_node's ``on_shutdown``): a running episode is reported aborted."""
    if node.running:
        node.abort('shutdown')


#: What ``plant_node --help`` says besides the parameters.
USAGE = NodeUsage('ehas_plant', 'plant_node', 'ehas_plant.plant_node',
                  'the electro-hydraulic actuator simulation (sim mode: owns time and steps in '
                  'lockstep with the controller; realtime mode: integrates on the wall clock)',
                  'plant_node', ('docs/interfaces.md', 'docs/model.md'))


def main(args=None):
    """Run the node until SIGINT/SIGTERM; a running episode is reported aborted."""
    return run_node('plant', PlantNode, (PlantError,), last_words, args, USAGE)


if __name__ == '__main__':
    sys.exit(main())
