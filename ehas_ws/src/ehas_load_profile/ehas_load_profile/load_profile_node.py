"""ROS 2 node ``load_profile``: publishes the scenario's reference and load (thin layer).

Sim mode: the samples are pure functions of time, so the node publishes them ahead of the plant
(``lookahead_steps`` control periods beyond the latest ``/clock``), on the episode's control grid
computed by the same :func:`ehas_load_profile.scenario.sample` call the ROS-free episode makes.
Realtime mode: a wall timer at ``control_rate`` publishes the scenario at the elapsed episode time.
The protocol is in docs/interfaces.md. Run with::

    python -m ehas_load_profile.load_profile_node --ros-args \
        --params-file ehas_ws/src/ehas_load_profile/config/load_profile_node.yaml
"""
import dataclasses
import sys
import time

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ehas_graph import contract
from ehas_graph.accounting import LoopAccount
from ehas_graph.contract import PISTON_JOINT, qos
from ehas_graph.diagnostics import DiagnosticsReporter
from ehas_graph.messages import JointStateLayout, WrenchStampedLayout, decode_clock
from ehas_graph.parameters import FieldSpec, SettingsBinding, declare, declare_time_mode, \
    use_sim_time
from ehas_graph.node_help import NodeUsage
from ehas_graph.runtime import run_node
from ehas_graph.stamps import ns_to_seconds, seconds_to_ns
from ehas_load_profile.errors import ScenarioError
from ehas_load_profile.scenario import ExcavatorScenario, build_scenario, sample

JOINT = PISTON_JOINT
MAX_LOOKAHEAD_STEPS = 250


def _field(name, description, unit, low, high):
    return FieldSpec(name, f'excavator scenario: {description}', unit, low, high)


#: The ExcavatorScenario fields as parameters (their defaults are the dataclass defaults).
SCENARIO_FIELDS = (
    _field('duration', 'scenario length', 's', 1e-3, 1e5),
    _field('stroke_length', 'total piston stroke L', 'm', 1e-3, 10.0),
    _field('end_stop_margin', 'clearance kept between the reference and either end stop', 'm',
           0.0, 5.0),
    _field('retracted_position', 'start, hold and end position of the dig cycle', 'm', 0.0, 10.0),
    _field('extended_position', 'digging position', 'm', 0.0, 10.0),
    _field('extend_start_time', 'start of the extension', 's', 0.0, 1e5),
    _field('extend_end_time', 'end of the extension', 's', 0.0, 1e5),
    _field('retract_start_time', 'start of the retraction', 's', 0.0, 1e5),
    _field('retract_end_time', 'end of the retraction', 's', 0.0, 1e5),
    _field('base_load', 'load force outside the digging bump (positive opposes extension)', 'N',
           -1e7, 1e7),
    _field('peak_load', 'load force at peak_load_time', 'N', -1e7, 1e7),
    _field('load_rise_start_time', 'start of the load rise', 's', 0.0, 1e5),
    _field('peak_load_time', 'time of the peak load', 's', 0.0, 1e5),
    _field('load_fall_end_time', 'end of the load fall', 's', 0.0, 1e5),
)
#: Every scenario parameter: the scenario's name and the excavator fields.
SCENARIO_PARAMETERS = (FieldSpec(
    'scenario', "'excavator' (parametric dig cycle), 'identification' (steps and a chirp for "
    "identifying the plant; takes duration, stroke_length and end_stop_margin) or a path to a "
    ".csv/.yaml duty cycle (columns time s, load N, optional reference m)"), *SCENARIO_FIELDS)


@dataclasses.dataclass
class _Episode:
    """The episode the node serves: origin, grid and (sim mode) the precomputed samples."""

    number: int
    start_time_ns: int
    control_period: float
    control_period_ns: int
    duration: float
    reference: object = None
    reference_rate: object = None
    load: object = None
    published: int = 0


def _samples(scenario, episode):
    """Reference (m), reference rate (m/s) and load (N) of ``episode``'s control grid."""
    time, reference, load = sample(scenario, episode.control_period, episode.duration)
    return reference, scenario.reference_rate(time), load


class LoadProfileNode(Node):
    """Scenario publisher node (see the module docstring).

    The node owns what both time modes share (the scenario parameters, the publishers, the
    episode origin from ``episode/status``, the services); the mode object chosen once at
    start-up (:data:`STREAM_MODES`) decides when samples are published.
    """

    def __init__(self, **kwargs):
        super().__init__('load_profile', **kwargs)
        time_mode = declare_time_mode(
            self, "'sim': samples ahead on the plant's episode grid; 'realtime': wall timer",
            ScenarioError)
        defaults = dataclasses.asdict(ExcavatorScenario())
        values = declare(self, SCENARIO_PARAMETERS, {'scenario': 'excavator', **defaults})
        declare(self, [
            FieldSpec('control_rate', 'realtime mode: publishing rate of reference and load', 'Hz',
                      1.0, 1e5, read_only=True),
            FieldSpec('lookahead_steps', 'sim mode: samples published ahead of the latest /clock',
                      'control periods', 2, MAX_LOOKAHEAD_STEPS, read_only=True)],
            {'control_rate': 1000.0, 'lookahead_steps': 200})
        self._scenario_name = values.pop('scenario')
        self._fields = values
        self.scenario = build_scenario(self._scenario_name, self._fields)
        self._binding = SettingsBinding(self, [spec.name for spec in SCENARIO_PARAMETERS],
                                        self._validate_scenario, self._apply_scenario,
                                        (ScenarioError, ParameterException))

        # Transient local with a deep history (contract.QOS): a reader matched after a burst was
        # sent still receives the window, and a recorder that falls behind catches up.
        self._reference_publisher = self.create_publisher(JointState, contract.REFERENCE_TOPIC,
                                                          qos('lookahead_publisher'))
        self._load_publisher = self.create_publisher(WrenchStamped, contract.LOAD_TOPIC,
                                                     qos('lookahead_publisher'))
        # Published as CDR bytes: a sim-mode refill is lookahead_steps messages in one burst,
        # and rclpy's message conversion would be a large part of it.
        self._reference_layout = JointStateLayout([JOINT], (1, 1, 0))
        self._load_layout = WrenchStampedLayout(JOINT)
        self.episode = None
        self.create_subscription(String, contract.STATUS_TOPIC, self._on_status, qos('status'))
        self.create_service(Trigger, contract.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, contract.START_EPISODE_SERVICE, self._on_start_episode)
        self.mode = STREAM_MODES[time_mode](self)
        #: Logged by run_node once the command line is checked (never by a refused node).
        self.ready_message = (f'load profile ready ({time_mode} mode, scenario '
                              f'{self._scenario_name!r}, duration {self.scenario.duration} s)')

    # --- parameters -------------------------------------------------------------------------

    def _validate_scenario(self, changes):
        name = changes.get('scenario', self._scenario_name)
        fields = {**self._fields, **{k: v for k, v in changes.items() if k != 'scenario'}}
        scenario = build_scenario(name, fields)
        return name, fields, scenario, self.mode.samples_for(scenario)

    def _apply_scenario(self, configuration, changes):
        for name, value in changes.items():
            old = self._scenario_name if name == 'scenario' else self._fields[name]
            self.get_logger().info(f'parameter {name}: {old!r} -> {value!r} (applies to '
                                   f'samples not yet published)')
        self._scenario_name, self._fields, self.scenario, arrays = configuration
        if arrays is not None and self.episode is not None:
            self.episode.reference, self.episode.reference_rate, self.episode.load = arrays

    # --- episodes ---------------------------------------------------------------------------

    def _on_status(self, msg):
        try:
            status = contract.decode_status(msg.data)
            number, start = status['episode'], status['start_time_ns']
            if start is None or status['status'] not in ('ready', 'started'):
                return
            if self.episode is not None and self.episode.number == number:
                return
            period = float(status['control_period'])
            episode = _Episode(number=int(number), start_time_ns=int(start),
                               control_period=period, control_period_ns=seconds_to_ns(period),
                               duration=float(status['duration']))
        except (ValueError, KeyError, TypeError) as exc:
            self.get_logger().error(f'episode/status: cannot read {msg.data!r} ({exc})')
            return
        self.arm(episode)

    def arm(self, episode):
        """Serve ``episode`` from now on (unless the mode cannot prepare it)."""
        if not self.mode.prepare(episode):
            return
        self.episode = episode
        self.get_logger().info(f'episode {episode.number}: scenario origin at '
                               f'{episode.start_time_ns} ns, {episode.duration} s')
        self.mode.armed()

    def _on_reset(self, request, response):
        self.episode = None
        response.success = True
        response.message = 'scenario origin forgotten; holding scenario time 0'
        return response

    def _on_start_episode(self, request, response):
        response.success, response.message = self.mode.start()
        return response

    def publish(self, stamp_ns, reference, reference_rate, load):
        """Publish one reference (m, m/s) and load (N) sample stamped ``stamp_ns``."""
        self._reference_publisher.publish(self._reference_layout.encode(stamp_ns, reference,
                                                                        reference_rate))
        self._load_publisher.publish(self._load_layout.encode(stamp_ns, (load, 0.0, 0.0)))


class LockstepStream:
    """Sim mode: the episode's samples, precomputed on its control grid, published
    ``lookahead_steps`` control periods ahead of the plant's latest ``/clock``."""

    time_mode = 'sim'

    def __init__(self, node):
        self.node = node
        use_sim_time(node, True, 'the plant owns time')
        self.lookahead_steps = node.get_parameter('lookahead_steps').value
        node.create_subscription(ClockMsg, contract.CLOCK_TOPIC, self.on_clock,
                                 qos('clock_reader'), raw=True)

    def samples_for(self, scenario):
        """The current episode's samples of ``scenario`` (None without an episode)."""
        episode = self.node.episode
        return None if episode is None else _samples(scenario, episode)

    def prepare(self, episode):
        """Compute ``episode``'s samples; False (logged) if the scenario cannot give them."""
        try:
            episode.reference, episode.reference_rate, episode.load = _samples(
                self.node.scenario, episode)
        except (ScenarioError, ParameterException) as exc:
            self.node.get_logger().error(f'episode {episode.number}: {exc}')
            return False
        return True

    def armed(self):
        """Publish the first window."""
        self._publish_ahead(0)

    def start(self):
        """Refused: in sim mode the plant starts episodes."""
        return False, ('sim mode: episodes start from the plant (plant/start_episode); this '
                       'service is for realtime graphs without a plant')

    def _publish_ahead(self, current_step):
        episode = self.node.episode
        end = min(episode.reference.size, current_step + self.lookahead_steps)
        # Refill only when half the window is used: fewer, larger bursts.
        if end - episode.published < self.lookahead_steps // 2 and end < episode.reference.size:
            return
        for k in range(episode.published, end):
            self.node.publish(episode.start_time_ns + k * episode.control_period_ns,
                              float(episode.reference[k]), float(episode.reference_rate[k]),
                              float(episode.load[k]))
        episode.published = max(episode.published, end)

    def on_clock(self, data):
        """/clock (CDR bytes): refill the window if it is half used."""
        episode = self.node.episode
        if episode is None or episode.published >= episode.reference.size:
            return
        now = decode_clock(data)
        self._publish_ahead(max(0, (now - episode.start_time_ns) // episode.control_period_ns))


class RealtimeStream:
    """Realtime mode: a steady timer at ``control_rate`` publishes the scenario at the elapsed
    episode time, stamped now."""

    time_mode = 'realtime'

    def __init__(self, node):
        self.node = node
        self.control_period = 1.0 / node.get_parameter('control_rate').value
        #: Periods published and missed (no inputs, so no late samples).
        self.account = LoopAccount(self.control_period)
        node.create_timer(self.control_period, self.tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsReporter(node, self.diagnostics)

    def diagnostics(self):
        """Level, message and counts since start-up for ``/diagnostics``."""
        level = self.account.level()
        message = 'publishing' + ('' if level == 'OK' else
                                  ': missed periods above the degraded threshold')
        return level, message, self.account.total.fields()

    def samples_for(self, scenario):
        """None: realtime samples are computed when published."""
        return None

    def prepare(self, episode):
        """Nothing to precompute."""
        return True

    def armed(self):
        """The next tick publishes the new episode's first sample."""

    def start(self):
        """Start the scenario now (a graph without the plant has nobody else to start it)."""
        node = self.node
        number = 1 if node.episode is None else node.episode.number + 1
        node.arm(_Episode(number=number, start_time_ns=node.get_clock().now().nanoseconds,
                          control_period=self.control_period,
                          control_period_ns=seconds_to_ns(self.control_period),
                          duration=node.scenario.duration))
        return True, f'scenario started now ({node.scenario.duration} s)'

    def tick(self):
        """Publish the scenario at the elapsed episode time, stamped now."""
        node = self.node
        self.account.tick(time.monotonic_ns(), late=False)
        now = node.get_clock().now().nanoseconds
        episode = node.episode
        scenario_time = 0.0
        if episode is not None:
            scenario_time = min(max(ns_to_seconds(now - episode.start_time_ns), 0.0),
                                episode.duration)
        scenario = node.scenario
        node.publish(now, scenario.reference(scenario_time),
                     scenario.reference_rate(scenario_time), scenario.load(scenario_time))


#: time_mode -> the load profile's behaviour in it.
STREAM_MODES = {mode.time_mode: mode for mode in (LockstepStream, RealtimeStream)}


#: What ``load_profile_node --help`` says besides the parameters.
USAGE = NodeUsage('ehas_load_profile', 'load_profile_node', 'ehas_load_profile.load_profile_node',
                  "the scenario's position reference and load force (the excavator dig cycle or "
                  'a duty-cycle file), on the plant\'s episode grid or a wall timer',
                  'load_profile_node', ('docs/interfaces.md', 'docs/scenario.md'))


def main(args=None):
    """Run the node until SIGINT/SIGTERM."""
    return run_node('load_profile', LoadProfileNode, (ScenarioError,), args=args, usage=USAGE)


if __name__ == '__main__':
    sys.exit(main())
