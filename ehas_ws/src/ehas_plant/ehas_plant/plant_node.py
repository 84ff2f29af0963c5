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
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ehas_graph import contract
from ehas_graph.contract import PISTON_JOINT, VALVE_JOINT, qos
from ehas_graph.messages import JointReader, JointStateLayout, WrenchStampedLayout, encode_clock, \
    read_force_x
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, declare_time_mode
from ehas_graph.runtime import run_node
from ehas_graph.stamps import ns_to_seconds, seconds_to_ns
from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.node_support import LockstepEpisode, SimulationSettings, check_initial_position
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


class PlantNode(Node):
    """Actuator simulation node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.time_mode = declare_time_mode(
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
        self.pvec = self.parameters.to_vector()
        self._binding = SettingsBinding(self, (*self._specs, *_SIMULATION_NAMES),
                                        self._validate_parameters, self._apply_parameters,
                                        (PlantError, ParameterException))

        self.state = model.initial_state(self.pvec, self.settings.initial_position)
        self._outputs = np.zeros(model.N_OUTPUTS)
        self._warm_up()
        # Deep history: a recorder that falls behind (a bag, a tuner client) catches up instead of
        # losing samples; the lockstep itself never has more than one state in flight.
        self._state_publisher = self.create_publisher(JointState, contract.STATE_TOPIC,
                                                      qos('recorded'))
        self._diagnostics_publisher = self.create_publisher(
            JointState, contract.DIAGNOSTICS_TOPIC, qos('recorded'))
        self._status_publisher = self.create_publisher(String, contract.STATUS_TOPIC,
                                                       qos('status'))
        # Taken raw and published as CDR bytes: rclpy's message conversion would cost more than
        # the model's whole control period (ehas_graph.messages).
        self._state_layout = JointStateLayout([STATE_JOINT], (1, 1, 1))
        self._diagnostics_layout = JointStateLayout([name for name, _, _ in DIAGNOSTICS],
                                                    (len(DIAGNOSTICS), 0, 0))
        self._command_reader = JointReader(COMMAND_JOINT, 'effort', (0, 0, 1))
        self._load_layout = WrenchStampedLayout(STATE_JOINT)
        self.create_service(Trigger, contract.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, contract.START_EPISODE_SERVICE, self._on_start_episode)
        self.episode_number = 0
        self.episode = None
        self.running = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.time_mode == 'sim':
            self._setup_sim()
        else:
            self._setup_realtime()
        self.get_logger().info(
            f'plant ready ({self.time_mode} mode, X0 = {self.parameters.leakage_opening} m, '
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
        return parameters, settings, parameters.to_vector()

    def _apply_parameters(self, configuration, changes):
        for name, value in changes.items():
            owner = self.parameters if name in self._specs else self.settings
            when = ('the next reset' if name in ('initial_position', 'episode_duration')
                    else 'the next control step')
            self.get_logger().info(f'parameter {name}: {getattr(owner, name)!r} -> {value!r} '
                                   f'(applies from {when})')
        self.parameters, self.settings, self.pvec = configuration

    # --- publishing -------------------------------------------------------------------------

    def _publish_status(self, status, reason=''):
        episode = self.episode
        if self.time_mode == 'sim':
            steps = episode.step
            episode_time = steps * episode.control_period
            start = episode.start_time_ns
            retransmissions, repeated = episode.retransmissions, episode.repeated_commands
        else:
            steps = self._realtime_steps
            start = self._realtime_start_ns
            episode_time = 0.0 if start is None else ns_to_seconds(self._realtime_now_ns - start)
            retransmissions = repeated = 0
        self._status_publisher.publish(String(data=contract.encode_status(
            episode=self.episode_number, status=status, mode=self.time_mode, steps=steps,
            steps_total=self.settings.steps if episode is None else episode.steps_total,
            sim_time=episode_time, start_time_ns=start,
            control_period=self.settings.control_period,
            duration=self.settings.episode_duration if episode is None else episode.duration,
            retransmissions=retransmissions, repeated_commands=repeated, reason=reason)))
        text = f'episode {self.episode_number} {status}: {steps} steps'
        if status == 'aborted':
            self.get_logger().warning(f'{text} ({reason})')
        else:
            self.get_logger().info(text)

    def _publish_state(self, stamp_ns, step, command, load):
        state = self.state
        outputs = self._outputs
        model.outputs(state, self.pvec, command, load, outputs)
        # Kept for a re-send: the repeat must be the same message, not a new measurement.
        self._state_bytes = self._state_layout.encode(
            stamp_ns, state[model.POSITION], state[model.VELOCITY],
            outputs[model.HYDRAULIC_FORCE])
        self._state_publisher.publish(self._state_bytes)
        decimation = self.settings.diagnostics_decimation
        if decimation and step % decimation == 0:
            self._diagnostics_publisher.publish(self._diagnostics_layout.encode(
                stamp_ns, *[(state if source == 'state' else outputs)[index]
                            for _, source, index in DIAGNOSTICS]))

    # --- sim mode ---------------------------------------------------------------------------

    def _setup_sim(self):
        if self.get_parameter('use_sim_time').value:
            self.get_logger().info('sim mode: switching use_sim_time off (this node is the clock)')
            self.set_parameters([Parameter('use_sim_time', value=False)])
        self._next_start_ns = 0
        self._progress_wall = 0.0
        self._clock_publisher = self.create_publisher(ClockMsg, contract.CLOCK_TOPIC,
                                                      qos('clock'))
        # Best effort (contract.QOS): a lost state or command is recovered by re-sending the
        # state (_check_lockstep). Transient local lookahead: samples the load profile sent
        # before this reader matched still arrive.
        command_sub = self.create_subscription(JointState, contract.VALVE_COMMAND_TOPIC,
                                               self._on_command_sim, qos('lockstep'), raw=True)
        load_sub = self.create_subscription(WrenchStamped, contract.LOAD_TOPIC, self._on_load_sim,
                                            qos('lookahead'), raw=True)
        self._peers = (
            (self._state_publisher.get_subscription_count, 'subscriber of actuator/state'),
            (command_sub.get_publisher_count, 'publisher of actuator/valve_command'),
            (load_sub.get_publisher_count, 'publisher of scenario/load'))
        self._first_state_pending = False
        self._state_bytes = b''
        self._state_sent_wall = 0.0
        self.create_timer(0.01, self._check_lockstep, clock=self._steady)
        self._publish_clock(0)

    def _publish_clock(self, stamp_ns):
        self._clock_publisher.publish(encode_clock(stamp_ns))

    def _on_reset(self, request, response):
        if self.running:
            self.abort('reset')
        self.episode_number += 1
        self.state = model.initial_state(self.pvec, self.settings.initial_position)
        if self.time_mode == 'sim':
            self.episode = LockstepEpisode(self.episode_number, self.state, self._next_start_ns,
                                           self.settings)
            self._publish_clock(self.episode.start_time_ns)
        else:
            self._realtime_start_ns = None
            self._realtime_steps = 0
        self._publish_status('ready')
        response.success = True
        response.message = (f'episode {self.episode_number} ready at position '
                            f'{self.settings.initial_position} m')
        return response

    def _on_start_episode(self, request, response):
        if self.running:
            response.success = False
            response.message = f'episode {self.episode_number} is running; reset first'
            return response
        if self.time_mode == 'sim':
            if self.episode is None or self.episode.step != 0:
                response.success = False
                response.message = 'no episode is ready; call reset first'
                return response
            self.running = True
            self._progress_wall = time.monotonic()
            self._first_state_pending = True
            self._publish_status('started')
            self._publish_first_state()
        else:
            if self._realtime_start_ns is not None:
                response.success = False
                response.message = 'this episode has already run; call reset first'
                return response
            self.running = True
            self._realtime_start_ns = self.get_clock().now().nanoseconds
            self._realtime_now_ns = self._realtime_start_ns
            self._realtime_steps = 0
            self._publish_status('started')
        response.success = True
        response.message = f'episode {self.episode_number} started'
        return response

    def _on_command_sim(self, data):
        stamp_ns, command = self._command_reader.read(data)
        if self.episode is None or not self.running:
            if self.episode is not None and self.episode.repeats_applied_command(stamp_ns,
                                                                                 command):
                return   # the answer to a state re-sent just before the last step
            # E.g. the controller's 0 V on shutdown: nothing to integrate between episodes.
            self.get_logger().info('actuator/valve_command outside an episode; ignored',
                                   throttle_duration_sec=THROTTLE)
            return
        if not math.isfinite(command):
            self.abort(f'valve command {command!r} V (joint {COMMAND_JOINT!r} effort) is not '
                        f'finite')
            return
        problem = self.episode.put_command(stamp_ns, command)
        if problem:
            self.get_logger().warning(f'actuator/valve_command: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        self._advance()

    def _on_load_sim(self, data):
        if self.episode is None or self.episode.done:
            return
        stamp_ns, load = read_force_x(data, self._load_layout)
        if not math.isfinite(load):
            self.get_logger().error(f'scenario/load: force.x = {load!r} N is not finite; dropped',
                                    throttle_duration_sec=THROTTLE)
            return
        problem = self.episode.loads.put(stamp_ns, load)
        if problem:
            self.get_logger().warning(f'scenario/load: {problem}; dropped',
                                      throttle_duration_sec=THROTTLE)
        if self.running:
            self._advance()

    def _advance(self):
        episode = self.episode
        while episode.try_advance(self.pvec):
            self._progress_wall = time.monotonic()
            # NaN and inf propagate through the sum: a third of np.all(np.isfinite()).
            if not math.isfinite(self.state.sum()):
                self.abort(f'the plant state became non-finite at step {episode.step}')
                return
            if episode.done:
                self.running = False
                self._next_start_ns = episode.end_time_ns
                self._publish_clock(episode.end_time_ns)
                self._publish_status('completed')
                return
            if episode.step % self.settings.clock_decimation == 0:
                self._publish_clock(episode.stamp)
            self._publish_state(episode.stamp, episode.step, episode.last_command,
                                episode.last_load)

    def abort(self, reason):
        """Stop the running episode and publish status ``aborted`` with ``reason``."""
        self.running = False
        if self.time_mode == 'sim':
            # Sim time jumps past every stamp this episode could have used, so nothing in flight
            # can ever match a step of the next episode.
            self._next_start_ns = self.episode.end_time_ns
            self._publish_clock(self._next_start_ns)
        self._publish_status('aborted', reason)
        if self.time_mode == 'sim':
            self.episode = None

    def _absent_peers(self):
        return [what for count, what in self._peers if count() == 0]

    def _publish_first_state(self):
        # A reliable volatile sample sent before its reader is matched is lost, so step 0 waits
        # until the controller and the load profile are connected.
        if self._absent_peers():
            return
        self._first_state_pending = False
        self._state_sent_wall = time.monotonic()
        self._publish_state(self.episode.stamp, 0, 0.0, 0.0)

    def _check_lockstep(self):
        if not self.running:
            return
        if self._first_state_pending:
            self._publish_first_state()
        now = time.monotonic()
        silence = now - self._progress_wall
        if silence > self.settings.lockstep_timeout:
            if self._first_state_pending:
                missing = 'connection: no ' + ', no '.join(self._absent_peers())
            else:
                missing = self.episode.missing()
            self.abort(f'no {missing} within lockstep_timeout = '
                       f'{self.settings.lockstep_timeout} s')
            return
        episode = self.episode
        interval = self.settings.state_retransmit_interval
        if (not self._first_state_pending and episode.stamp not in episode.commands
                and now - max(self._progress_wall, self._state_sent_wall) >= interval):
            # Lost on the way (either direction) or just late: the controller answers a state it
            # has answered before with the same command, so a re-send is always safe.
            self._state_publisher.publish(self._state_bytes)
            self._state_sent_wall = now
            episode.retransmissions += 1
            self.get_logger().info(
                f'no actuator/valve_command stamped {episode.stamp} ns (step {episode.step}) '
                f'within state_retransmit_interval = {interval} s; state sent again '
                f'({episode.retransmissions} this episode)', throttle_duration_sec=THROTTLE)

    # --- realtime mode ----------------------------------------------------------------------

    def _setup_realtime(self):
        self._command = 0.0
        self._load = 0.0
        self._realtime_start_ns = None
        self._realtime_now_ns = 0
        self._realtime_steps = 0
        self._last_tick = None
        self.create_subscription(JointState, contract.VALVE_COMMAND_TOPIC,
                                 self._on_command_realtime, qos('realtime'), raw=True)
        self.create_subscription(WrenchStamped, contract.LOAD_TOPIC, self._on_load_realtime,
                                 qos('realtime'), raw=True)
        self.create_timer(self.settings.control_period, self.realtime_tick, clock=self._steady)

    def _on_command_realtime(self, data):
        _, command = self._command_reader.read(data)
        if math.isfinite(command):
            self._command = command
        else:
            self.get_logger().error(f'actuator/valve_command: {command!r} V is not finite; '
                                    f'holding {self._command} V', throttle_duration_sec=THROTTLE)

    def _on_load_realtime(self, data):
        _, load = read_force_x(data, self._load_layout)
        if math.isfinite(load):
            self._load = load

    def realtime_tick(self):
        """Integrate the elapsed wall time with the newest command and load; publish the state."""
        tick = time.monotonic()
        period = self.settings.control_period
        if self._last_tick is not None:
            elapsed = min(tick - self._last_tick, MAX_REALTIME_GAP_PERIODS * period)
            substeps = max(1, math.ceil(self.settings.n_substeps * elapsed / period - 1e-9))
            model.advance(self.state, self.pvec, self._command, self._load, elapsed, substeps)
        self._last_tick = tick
        now_ns = self.get_clock().now().nanoseconds
        self._realtime_steps += 1
        self._publish_state(now_ns, self._realtime_steps, self._command, self._load)
        if not np.all(np.isfinite(self.state)):
            self.get_logger().error('the plant state became non-finite; reset to the initial '
                                    'state', throttle_duration_sec=THROTTLE)
            self.state = model.initial_state(self.pvec, self.settings.initial_position)
            if self.running:
                self.abort('the plant state became non-finite')
            return
        if self.running:
            self._realtime_now_ns = now_ns
            if now_ns - self._realtime_start_ns >= seconds_to_ns(self.settings.episode_duration):
                self.running = False
                self._publish_status('completed')


def _shutdown(node):
    if node.running:
        node.abort('shutdown')


def main(args=None):
    """Run the node until SIGINT/SIGTERM; a running episode is reported aborted."""
    return run_node('plant', PlantNode, (PlantError,), _shutdown, args)


if __name__ == '__main__':
    sys.exit(main())
