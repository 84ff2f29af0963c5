"""Client of the live node graph: set gains and plant parameters, reset, run and record episodes.

Follows the client sequence of docs/interfaces.md: subscribe to ``episode/status``
(transient-local), set parameters through the standard services, reset the controller, the load
profile and the plant (last), wait for ``ready``, start the episode and wait for ``completed`` or
``aborted``. One :class:`GraphClient` drives one graph copy (one namespace); several clients may
share one rclpy node and run their episodes at the same time with :func:`run_episodes` (each
copy may run on another host of the same ROS domain).

The recorded feedback is turned into the fitness exactly as ``ehas_pso_tuner.episode`` does:
``ITAE = sum_k t_k |r_k - y_k| T`` on the control grid ``t_k = k T``, the feedback ``y_k`` and the
reference ``r_k`` matched by their stamps (sim mode: exact integer nanoseconds). In real-time mode
the recorded samples are resampled onto the same grid (linear interpolation in their stamps).

The client spins its node's executor; a node without one gets rclpy's events executor
(:func:`ehas_graph.runtime.make_executor`), on which a recorded sample costs a few microseconds
instead of the few hundred of ``SingleThreadedExecutor``: the recorder keeps up with a lockstep
several times faster than real time and this process stays off its critical path. The
recording subscriptions live on a node of their own (not seen as a peer by
:meth:`GraphClient.wait_for_graph`) on the same executor.
"""
import collections
import dataclasses
import math
import time

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from ehas_fuzzy_controller.safety import ControllerSettings
from ehas_graph import contract
from ehas_graph.runtime import make_executor
from ehas_graph.contract import CONTROLLER, LOAD_PROFILE, PISTON_JOINT, PLANT, VALVE_JOINT, qos
from ehas_graph.messages import (JOINT_STATE_FIELDS, JointStateLayout, WrenchStampedLayout,
                                 joint_value, read_force_x)
from ehas_graph.stamps import seconds_to_ns, stamp_to_ns
from ehas_load_profile.scenario import ExcavatorScenario, load_scenario
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.episode import DEFAULT_ERROR_LIMIT, itae_on_grid, run_episode
from ehas_pso_tuner.errors import GraphError, TunerError, check_real
from ehas_pso_tuner.tools.param import ParamClient, ParamToolError, python_value
from ehas_pso_tuner.tuning import GAIN_NAMES

# The readers are as deep as the recorded publishers (contract.QOS 'recorded'): enough for
# everything a lockstep episode can have in flight between two drains.

# Executor wait between recorder drains (s). Every executor pass costs tens of microseconds of
# Python, so a shorter wait only burns the CPU the lockstep needs; the readers' depth holds
# what arrives in between, and an episode's end is seen at most this late.
_POLL_S = 0.005
#: Without a plant: seconds the actuator must stay within settle_tolerance before a start.
SETTLE_HOLD_S = 0.2
#: Wall seconds given to the transient-local episode/status history after discovery.
STATUS_SETTLE_S = 0.3
#: Wall seconds to wait, after the plant announced the end, for samples still in flight.
RECORDING_GRACE_S = 2.0
#: Sim episodes re-run when samples were lost on the way to this recorder (they are
#: deterministic, so a re-run records the same episode).
RECORD_RETRIES = 2


class ParameterRefused(GraphError):
    """A graph node refused a SetParameters request (nothing changed); the message has why."""


class RecordingIncomplete(GraphError):
    """Samples of a completed episode never reached this client (see RECORD_RETRIES)."""


@dataclasses.dataclass(frozen=True)
class EpisodeLimits:
    """Abort limits of a graph episode, the same as ``episode.run_episode``'s (SI).

    Attributes
    ----------
    error_limit : float
        Abort when ``|r_k - y_k|`` exceeds it (m), > 0.
    min_position, max_position : float
        Abort when the measured position leaves ``[min_position, max_position]`` (m).
    """

    error_limit: float = DEFAULT_ERROR_LIMIT
    min_position: float = 0.0
    max_position: float = math.inf

    def __post_init__(self):
        check_real('error_limit', self.error_limit, 0.0, min_inclusive=False, unit='m')
        check_real('min_position', self.min_position, unit='m')
        if not (isinstance(self.max_position, (int, float)) and not isinstance(
                self.max_position, bool) and self.max_position > self.min_position):
            raise TunerError(f'max_position={self.max_position!r} is not allowed: use a number '
                             f'greater than min_position={self.min_position!r} m (inf: none)')

    def violation(self, reference, position):
        """Return why ``(reference, position)`` (m) breaks a limit, or ``''``."""
        if not (self.min_position <= position <= self.max_position):
            return (f'stroke_limit: position {position!r} m outside [{self.min_position}, '
                    f'{self.max_position}] m')
        if abs(reference - position) > self.error_limit:
            return (f'error_limit: tracking error {reference - position!r} m beyond '
                    f'{self.error_limit} m')
        return ''


@dataclasses.dataclass(frozen=True)
class GraphSettings:
    """The settings a graph copy runs with, as the ROS-free cores' objects.

    Attributes
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Every PlantParameters field, read from the plant node.
    controller : ehas_fuzzy_controller.safety.ControllerSettings
        Gains, output limit, control rate, rule table and limits, read from the controller.
    scenario : ehas_load_profile.scenario.ExcavatorScenario or FileScenario
        Built from the load profile's parameters as the node builds it.
    n_substeps : int
        The plant's RK4 substeps per control period.
    initial_position : float
        The plant's reset position (m); ``run_episode`` starts at ``r_0``, so the two agree
        only when this equals the scenario's start.
    """

    plant_params: object
    controller: object
    scenario: object
    n_substeps: int
    initial_position: float

    def run_ros_free(self, duration=None):
        """Run ``episode.run_episode`` with these settings; return its ``EpisodeResult``."""
        return run_episode(self.plant_params, self.controller.gains, self.scenario, duration,
                           n_substeps=self.n_substeps, rules=self.controller.rules)


@dataclasses.dataclass(frozen=True, eq=False)
class GraphEpisode:
    """One episode recorded from the graph (SI units, one row per control period).

    Attributes
    ----------
    namespace : str
        Graph copy it ran on.
    episode : int
        Episode number announced by the plant (-1 without a plant node).
    status : str
        ``'completed'``, ``'aborted'`` (by the plant) or a limit name (``'error_limit'``,
        ``'stroke_limit'``) when this client aborted it.
    reason : str
        Why it was aborted (``''`` when completed).
    mode : str
        ``'sim'`` or ``'realtime'``.
    control_period : float
        T (s).
    time : numpy.ndarray
        ``t_k = k T`` (s).
    reference, reference_rate : numpy.ndarray
        ``r_k`` (m), its rate (m/s).
    position, velocity, hydraulic_force : numpy.ndarray
        Feedback ``y_k`` (m), piston velocity (m/s), hydraulic force (N).
    command : numpy.ndarray
        Valve command answering the feedback of step k (V); NaN where none was recorded.
    load : numpy.ndarray
        Load force (N, positive opposes extension).
    steps : int
        Control periods with feedback recorded.
    itae : float
        ``sum_k t_k |r_k - y_k| T`` (m s^2); ``inf`` unless completed within the limits.
    """

    namespace: str
    episode: int
    status: str
    reason: str
    mode: str
    control_period: float
    time: np.ndarray
    reference: np.ndarray
    reference_rate: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    hydraulic_force: np.ndarray
    command: np.ndarray
    load: np.ndarray
    steps: int
    itae: float

    @property
    def ok(self):
        """bool: completed and within the limits (the ITAE is finite)."""
        return self.status == 'completed'


class _Recorder:
    """Stamped samples of one episode, kept by stamp (ns).

    A sim-mode state or command can arrive twice with the same stamp: the plant re-sends a state
    whose command is late or lost, and the controller answers it again with the same command.
    Such repeats are equal to the first copy; a second value for a stamp is a conflict.
    """

    def __init__(self):
        self.state = {}
        self.reference = {}
        self.command = {}
        self.load = {}
        self.conflicts = 0
        # Feedback stamps in arrival order not yet checked against the limits.
        self.unchecked = []
        self.latest_reference = None

    def put(self, table, stamp, value):
        if table.get(stamp, value) != value:
            self.conflicts += 1
        table[stamp] = value


class GraphClient:
    """Drive one copy of the node graph (plant or driver, fuzzy controller, load profile).

    Parameters
    ----------
    node : rclpy.node.Node
        Node that owns the service clients and the status subscription. It is spun by this
        client (through its executor, or a new single-threaded one); nobody else may spin it
        while a call of this client runs. Several clients may share it.
    namespace : str
        Namespace of the graph copy (``''`` for the root, e.g. ``'copy1'``).
    timeout : float
        Seconds to wait for a service or a status answer, s.
    with_plant : bool
        False when a real actuator driver replaces the plant node: there is then no
        ``plant/reset`` / ``episode/status``, and an episode is a window of wall time started
        with ``load_profile/start_episode`` (real-time mode only).
    settle_tolerance : float
        Without a plant node: distance to the scenario's start position (m) the actuator must
        reach before an episode starts.
    record_command_and_load : bool
        Also record ``actuator/valve_command`` and ``scenario/load`` (for plots and logs).
        The fitness needs only feedback and reference; without the other two this process
        takes half the messages (about 40 us of Python each), which matters on a loaded
        machine where a recorder that lags loses samples.
    """

    def __init__(self, node, namespace='', timeout=10.0, with_plant=True,
                 settle_tolerance=1e-3, record_command_and_load=True):
        self.node = node
        self.namespace = namespace.strip('/')
        self.timeout = check_real('timeout', timeout, 0.0, min_inclusive=False, unit='s')
        self.with_plant = bool(with_plant)
        self.settle_tolerance = check_real('settle_tolerance', settle_tolerance, 0.0,
                                           min_inclusive=False, unit='m')
        executor = node.executor
        if executor is None:
            executor = make_executor(context=node.context)
            executor.add_node(node)
        # Held strongly: a node refers to its executor only weakly.
        self.executor = executor
        self._params = {name: ParamClient(node, self._full(name), self.timeout, executor)
                        for name in (PLANT, CONTROLLER, LOAD_PROFILE)}
        self._service_clients = {}
        # Only the last few matter: a reset waits for the newest 'ready'.
        self._statuses = collections.deque(maxlen=100)
        self._status_sub = node.create_subscription(
            String, self._full(contract.STATUS_TOPIC), self._on_status, qos('status')) \
            if self.with_plant else None
        self._recorder_node = rclpy.create_node(
            f'graph_client_recorder_{id(self):x}', namespace='/' + self.namespace
            if self.namespace else '/', context=node.context, start_parameter_services=False)
        self._recorder = None
        self._samples_seen = 0
        self.record_command_and_load = bool(record_command_and_load)
        topics = [(contract.STATE_TOPIC, JointState, self._on_state),
                  (contract.REFERENCE_TOPIC, JointState, self._on_reference)]
        if self.record_command_and_load:
            topics += [(contract.VALVE_COMMAND_TOPIC, JointState, self._on_command),
                       (contract.LOAD_TOPIC, WrenchStamped, self._on_load)]
        # Taken raw and decoded with the nodes' own CDR layouts (about 1 us per sample against
        # about 10 us through rclpy's message conversion), so that this recorder keeps up with
        # a lockstep graph several times faster than real time.
        for topic, msg_type, handler in topics:
            self._recorder_node.create_subscription(
                msg_type, self._full(topic), self._recording(handler), qos('recorded'), raw=True)
        self.executor.add_node(self._recorder_node)
        self._mode = None

    def _full(self, name):
        return f'/{self.namespace}/{name}' if self.namespace else f'/{name}'

    def close(self):
        """Destroy what this client created (the shared ``node`` stays the caller's)."""
        for client in self._params.values():
            client.close()
        for client in self._service_clients.values():
            self.node.destroy_client(client)
        self._service_clients.clear()
        if self._status_sub is not None:
            self.node.destroy_subscription(self._status_sub)
        self.executor.remove_node(self._recorder_node)
        self._recorder_node.destroy_node()

    # --- parameters -------------------------------------------------------------------------

    def get_parameters(self, node_name, names):
        """Return ``{name: value}`` of parameters of one graph node.

        Parameters
        ----------
        node_name : str
            ``'plant'``, ``'fuzzy_controller'`` or ``'load_profile'`` (relative to the namespace).
        names : sequence of str
            Parameter names.

        Raises
        ------
        GraphError
            If the node does not answer or a parameter is not declared.
        """
        client = self._param_client(node_name)
        try:
            values = client.get(list(names))
        except ParamToolError as exc:
            raise GraphError(str(exc)) from None
        result = {}
        for name, value in zip(names, values):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                raise GraphError(f'parameter {name!r} is not declared on {client.remote_node}')
            result[name] = python_value(value)
        return result

    def set_parameters(self, node_name, **values):
        """Set parameters of one graph node atomically (all or none).

        Parameters
        ----------
        node_name : str
            ``'plant'``, ``'fuzzy_controller'`` or ``'load_profile'``.
        **values
            Parameter name -> value (bool, int, float, str or a list of one of these); an int
            given for a double parameter is sent as a double.

        Raises
        ------
        ParameterRefused
            With the node's reason when it refuses the change (nothing changed then).
        GraphError
            If it does not answer.
        """
        client = self._param_client(node_name)
        integers = [name for name, value in values.items()
                    if isinstance(value, int) and not isinstance(value, bool)]
        if integers:
            try:
                declared = dict(zip(integers, client.types(integers)))
            except ParamToolError as exc:
                raise GraphError(str(exc)) from None
            values = {name: float(value) if declared.get(name) == ParameterType.PARAMETER_DOUBLE
                      else value for name, value in values.items()}
        request = SetParametersAtomically.Request(parameters=[
            ParameterMsg(name=name, value=Parameter(name, value=value).get_parameter_value())
            for name, value in values.items()])
        result = self._call(SetParametersAtomically, f'{node_name}/set_parameters_atomically',
                            request).result
        if not result.successful:
            raise ParameterRefused(f'{client.remote_node} refused {values}: {result.reason}')

    def set_gains(self, ki, kp, ku):
        """Set the controller's KI (1/m), KP (s/m) and KU (V) together.

        Raises
        ------
        ParameterRefused
            With the controller's reason if it refuses them (the old gains stay).
        """
        self.set_parameters(CONTROLLER, **dict(zip(GAIN_NAMES, (float(ki), float(kp),
                                                                 float(ku)))))

    def get_gains(self):
        """Return the controller's ``(KI, KP, KU)``."""
        values = self.get_parameters(CONTROLLER, GAIN_NAMES)
        return tuple(values[name] for name in GAIN_NAMES)

    def set_plant_parameters(self, **values):
        """Set plant parameters (e.g. ``leakage_opening=235e-5``) at once; see set_parameters."""
        self.set_parameters(PLANT, **values)

    def settings(self):
        """Read the plant, controller and load-profile parameters; return :class:`GraphSettings`.

        Raises
        ------
        GraphError
            If a node does not answer or a value is refused by the core's dataclass.
        """
        plant_names = list(PlantParameters.specs())
        controller_names = [f.name for f in dataclasses.fields(ControllerSettings)]
        plant = self.get_parameters(PLANT, plant_names + ['n_substeps', 'initial_position'])
        controller = self.get_parameters(CONTROLLER, controller_names)
        scenario = self.scenario()
        try:
            return GraphSettings(
                plant_params=PlantParameters(**{name: plant[name] for name in plant_names}),
                controller=ControllerSettings(**controller), scenario=scenario,
                n_substeps=plant['n_substeps'], initial_position=plant['initial_position'])
        except (ValueError, TypeError) as exc:
            raise GraphError(f'the graph in namespace {self.namespace!r} runs settings the '
                             f'cores refuse: {exc}') from None

    def scenario(self):
        """Return the load profile's scenario, built from its parameters as the node builds it.

        Raises
        ------
        GraphError
            If the node does not answer or the scenario core refuses its parameters.
        """
        scenario_names = [f.name for f in dataclasses.fields(ExcavatorScenario)]
        profile = self.get_parameters(LOAD_PROFILE, scenario_names + ['scenario'])
        fields = {name: profile[name] for name in scenario_names}
        try:
            if profile['scenario'] == 'excavator':
                return load_scenario('excavator', **fields)
            # The excavator fields give the stroke and the reference of a file without one.
            excavator = ExcavatorScenario(**fields)
            return load_scenario(profile['scenario'], stroke_length=excavator.stroke_length,
                                 default_reference=excavator)
        except (ValueError, TypeError) as exc:
            raise GraphError(f'the load profile in namespace {self.namespace!r} runs a scenario '
                             f'the core refuses: {exc}') from None

    def _param_client(self, node_name):
        if node_name not in self._params:
            raise GraphError(f'node_name={node_name!r} is not allowed: use one of '
                             f'{sorted(self._params)}')
        return self._params[node_name]

    # --- services and status ----------------------------------------------------------------

    def _call(self, srv_type, service, request):
        full = self._full(service)
        client = self._service_clients.get(full)
        if client is None:
            client = self._service_clients[full] = self.node.create_client(srv_type, full)
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise GraphError(f'service {full} is not available after {self.timeout:g} s: is the '
                             f'graph running in namespace {self.namespace!r} on this '
                             f'ROS_DOMAIN_ID?')
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=self.timeout)
        if not future.done():
            client.remove_pending_request(future)
            raise GraphError(f'service {full} did not answer within {self.timeout:g} s')
        return future.result()

    def _trigger(self, service):
        response = self._call(Trigger, service, Trigger.Request())
        if not response.success:
            raise GraphError(f'{self._full(service)} failed: {response.message}')
        return response.message

    def _on_status(self, msg):
        try:
            status = contract.decode_status(msg.data)
        except ValueError:
            self.node.get_logger().error(f'{self._full(contract.STATUS_TOPIC)}: not JSON: {msg.data!r}')
            return
        self._statuses.append(status)

    def _latest_status(self, episode=None, states=None):
        for status in reversed(self._statuses):
            if episode is not None and status.get('episode') != episode:
                continue
            if states is None or status.get('status') in states:
                return status
        return None

    def _spin_until(self, predicate, timeout, what):
        return _spin_until([self], predicate, timeout, what)

    def wait_for_graph(self, timeout=30.0):
        """Wait until the services an episode needs are available (nodes started).

        Parameters
        ----------
        timeout : float
            Seconds, s.

        Raises
        ------
        GraphError
            Naming the services still missing after ``timeout``.
        """
        names = [f'{CONTROLLER}/reset', f'{LOAD_PROFILE}/reset']
        names += [f'{PLANT}/reset', f'{PLANT}/start_episode'] if self.with_plant else \
            [f'{LOAD_PROFILE}/start_episode']
        clients = []
        for name in names:
            full = self._full(name)
            if full not in self._service_clients:
                self._service_clients[full] = self.node.create_client(Trigger, full)
            clients.append(self._service_clients[full])
        deadline = time.monotonic() + timeout
        try:
            self._spin_until(lambda: all(c.service_is_ready() for c in clients), timeout,
                             'the graph services')
        except GraphError:
            missing = [c.srv_name for c in clients if not c.service_is_ready()]
            raise GraphError(f'services {missing} are not available after {timeout:g} s: start '
                             f'the graph in namespace {self.namespace!r} on this ROS_DOMAIN_ID '
                             f'(scripts/run_sim.sh)') from None
        endpoints = [(contract.STATE_TOPIC, 'publisher'), (contract.STATE_TOPIC, 'subscription'),
                     (contract.VALVE_COMMAND_TOPIC, 'publisher'),
                     (contract.REFERENCE_TOPIC, 'publisher'),
                     (contract.REFERENCE_TOPIC, 'subscription')]
        if self.with_plant:
            endpoints += [(contract.VALVE_COMMAND_TOPIC, 'subscription'),
                          (contract.LOAD_TOPIC, 'publisher'), (contract.LOAD_TOPIC, 'subscription'),
                          (contract.STATUS_TOPIC, 'publisher')]
        # Samples a reliable volatile writer sends before its reader is matched are lost, so
        # every lockstep endpoint must be in the graph before the first episode.
        self._spin_until(lambda: not self._missing_endpoints(endpoints),
                         max(deadline - time.monotonic(), 0.1),
                         f'the graph endpoints {self._missing_endpoints(endpoints)}')
        if self.with_plant:
            # The transient-local history of episode/status arrives shortly after matching;
            # reset() must know the plant's last episode number to recognise the new 'ready'.
            settle = time.monotonic() + STATUS_SETTLE_S
            self._spin_until(lambda: time.monotonic() > settle, STATUS_SETTLE_S + 1.0,
                             'the episode/status history')
        if self.mode == 'realtime':
            # A real-time loop runs all the time: wait until the controller answers feedback,
            # so that an episode does not start while nodes are still discovering each other.
            recorder = self._recorder = _Recorder()

            def flowing():
                answered = (set(recorder.command) & set(recorder.state)
                            if self.record_command_and_load else recorder.state)
                return bool(answered) and bool(recorder.reference)
            try:
                self._spin_until(flowing,
                                 max(deadline - time.monotonic(), 0.1),
                                 'the controller to answer feedback')
            finally:
                self._recorder = None

    def _missing_endpoints(self, endpoints):
        own = self._recorder_node.get_name()
        missing = []
        for topic, kind in endpoints:
            get = (self.node.get_publishers_info_by_topic if kind == 'publisher'
                   else self.node.get_subscriptions_info_by_topic)
            if not any(info.node_name != own for info in get(self._full(topic))):
                missing.append(f'{kind} of {self._full(topic)}')
        return missing

    @property
    def mode(self):
        """str: the graph's time mode (``'sim'`` or ``'realtime'``), read from the controller."""
        if self._mode is None:
            self._mode = self.get_parameters(CONTROLLER, ['time_mode'])['time_mode']
        return self._mode

    def reset(self):
        """Reset controller, load profile and plant (in that order) and wait for ``ready``.

        Returns
        -------
        dict
            The plant's ``ready`` status (``episode``, ``start_time_ns``, ``control_period``,
            ``duration``, ...); without a plant node, ``{}``.
        """
        self._trigger(f'{CONTROLLER}/reset')
        self._trigger(f'{LOAD_PROFILE}/reset')
        if not self.with_plant:
            return {}
        previous = self._latest_status()
        after = -1 if previous is None else previous.get('episode', -1)
        self._trigger(f'{PLANT}/reset')
        return self._spin_until(
            lambda: next((s for s in reversed(self._statuses) if s.get('status') == 'ready'
                          and s.get('episode', -1) > after), None),
            self.timeout, f'{self._full(PLANT)} to announce ready')

    # --- episodes ---------------------------------------------------------------------------

    def start_episode(self, duration=None, limits=None, fallback_gains=None, gains=None):
        """Reset the graph and start one episode; return a handle for :meth:`finish_episode`.

        Without a plant node nothing can teleport the actuator back to the start, so after the
        reset (the load profile then holds the scenario's start reference) the client waits
        until the actuator has stayed within ``settle_tolerance`` of it for ``SETTLE_HOLD_S``,
        under the gains already on the controller, then resets the controller, applies
        ``gains`` and starts the scenario.

        Parameters
        ----------
        duration : float, optional
            Episode length (s); sets the plant's ``episode_duration`` first. Default: the
            plant's ``episode_duration``, or without a plant node the scenario's duration.
        limits : EpisodeLimits, optional
            Abort limits checked on every recorded sample (default ``EpisodeLimits()``).
        fallback_gains : tuple of float, optional
            (KI, KP, KU) to put back on the controller the moment a limit is broken (the
            last good set; see :class:`GainRollback`).
        gains : tuple of float, optional
            (KI, KP, KU) to run the episode with (default: the controller's current ones).

        Raises
        ------
        ParameterRefused
            If the controller refuses ``gains`` (the episode does not start).
        GraphError
            If a node does not answer, or a driver's actuator does not settle in time.
        """
        limits = EpisodeLimits() if limits is None else limits
        if not isinstance(limits, EpisodeLimits):
            raise GraphError(f'limits={limits!r} is not allowed: use an EpisodeLimits')
        if duration is not None:
            duration = check_real('duration', duration, 0.0, min_inclusive=False, unit='s')
            if self.with_plant:
                self.set_parameters(PLANT, episode_duration=duration)
        elif not self.with_plant:
            duration = float(self.scenario().duration)
        if not self.with_plant and self.mode != 'realtime':
            raise GraphError(f'with_plant=False is not allowed in {self.mode!r} mode: a driver '
                             f'graph runs in realtime mode (docs/driver.md)')
        # Record from before the reset: the load profile publishes its first samples the moment
        # the plant announces ready. Older leftovers fall outside the episode's stamp window.
        recorder = self._recorder = _Recorder()
        if gains is not None and self.with_plant:
            self.set_gains(*gains)
        reset_ns = self.node.get_clock().now().nanoseconds
        ready = self.reset()
        if not self.with_plant:
            self._settle(recorder, reset_ns)
            if gains is not None:
                self.set_gains(*gains)
        run = _EpisodeRun(self, ready, duration, limits, fallback_gains, recorder)
        if self.with_plant:
            self._start_plant_episode()
        else:
            self._trigger(f'{LOAD_PROFILE}/start_episode')
            run.start_ns = self.node.get_clock().now().nanoseconds
        return run

    def _settle(self, recorder, since_ns):
        hold_ns = seconds_to_ns(SETTLE_HOLD_S)

        def settled():
            latest = recorder.latest_reference
            fresh = sorted(s for s in recorder.state if s >= since_ns)
            if not fresh or latest is None or latest[0] < since_ns or \
                    fresh[-1] - fresh[0] < hold_ns:
                return False
            # In tolerance for the whole hold window: there, not just passing through.
            window = [s for s in fresh if s >= fresh[-1] - hold_ns]
            return all(abs(latest[1] - recorder.state[s][0]) <= self.settle_tolerance
                       for s in window)
        self._spin_until(settled, self.timeout,
                         f'the actuator to settle within {self.settle_tolerance} m of the '
                         f'scenario start')
        # The episode starts from a fresh law (u_{-1} = 0), as after a plant reset.
        self._trigger(f'{CONTROLLER}/reset')

    def _start_plant_episode(self):
        service = self._full(f'{PLANT}/start_episode')
        deadline = time.monotonic() + self.timeout
        while True:
            response = self._call(Trigger, f'{PLANT}/start_episode', Trigger.Request())
            if response.success:
                return
            # The plant refuses while it does not yet see its lockstep peers (discovery of
            # freshly started nodes); anything else is a real refusal.
            if 'not connected' not in response.message or time.monotonic() > deadline:
                raise GraphError(f'{service} failed: {response.message}')
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.02)

    def finish_episode(self, run, timeout=None):
        """Wait for the episode of ``run`` to end and return its :class:`GraphEpisode`."""
        timeout = self._episode_timeout(run, timeout)
        self._spin_until(run.poll, timeout, f'episode {run.episode} to end')
        return run.result()

    def run_episode(self, duration=None, timeout=None, limits=None, fallback_gains=None,
                    gains=None):
        """Reset, run one episode and return it recorded, with its ITAE.

        Parameters
        ----------
        duration : float, optional
            Episode length (s); default as :meth:`start_episode`.
        timeout : float, optional
            Wall seconds to wait for the end (default: 30 s plus ten times the episode length).
        limits, fallback_gains, gains
            See :meth:`start_episode`.

        Returns
        -------
        GraphEpisode

        Raises
        ------
        GraphError
            If a node does not answer or the episode does not end in time;
            :class:`RecordingIncomplete` if feedback or reference samples were lost (the ITAE
            would be wrong) in real time, or in sim mode ``RECORD_RETRIES + 1`` times in a row.
        """
        for attempt in range(RECORD_RETRIES + 1):
            run = self.start_episode(duration, limits, fallback_gains, gains)
            try:
                return self.finish_episode(run, timeout)
            except RecordingIncomplete as exc:
                if run.mode != 'sim' or attempt == RECORD_RETRIES:
                    raise
                self.node.get_logger().warning(f'{exc}; re-running the deterministic episode')

    def _episode_timeout(self, run, timeout):
        if timeout is None:
            return 30.0 + 10.0 * run.duration
        return check_real('timeout', timeout, 0.0, min_inclusive=False, unit='s')

    # --- recording --------------------------------------------------------------------------

    def poll_recorder(self):
        """Run the recorder's callbacks for every sample that has arrived (no wait)."""
        # One spin_once serves one executor event (often a single sample): repeat until one
        # serves nothing.
        while True:
            seen = self._samples_seen
            self.executor.spin_once(timeout_sec=0.0)
            if self._samples_seen == seen:
                return

    def _recording(self, handler):
        def record(data):
            self._samples_seen += 1
            # Samples outside a recording window (between episodes) are dropped.
            if self._recorder is not None:
                handler(data)
        return record

    def _on_state(self, data):
        stamp, (position, velocity, force) = _read_joint(data, _STATE_LAYOUT)
        if math.isnan(position):
            return
        self._recorder.put(self._recorder.state, stamp, (position, velocity, force))
        self._recorder.unchecked.append(stamp)

    def _on_reference(self, data):
        stamp, (position, rate) = _read_joint(data, _REFERENCE_LAYOUT)
        if math.isnan(position):
            return
        self._recorder.put(self._recorder.reference, stamp, (position, rate))
        latest = self._recorder.latest_reference
        if latest is None or stamp >= latest[0]:
            self._recorder.latest_reference = (stamp, position)

    def _on_command(self, data):
        stamp, (command,) = _read_joint(data, _COMMAND_LAYOUT, VALVE_JOINT)
        if not math.isnan(command):
            self._recorder.put(self._recorder.command, stamp, command)

    def _on_load(self, data):
        self._recorder.put(self._recorder.load, *read_force_x(data, _LOAD_LAYOUT))


#: Layouts the graph's publishers use (docs/architecture.md topic contract): the fast path.
_STATE_LAYOUT = JointStateLayout([PISTON_JOINT], (1, 1, 1))
_REFERENCE_LAYOUT = JointStateLayout([PISTON_JOINT], (1, 1, 0))
_COMMAND_LAYOUT = JointStateLayout([VALVE_JOINT], (0, 0, 1))
_LOAD_LAYOUT = WrenchStampedLayout(PISTON_JOINT)


def _read_joint(data, layout, joint=PISTON_JOINT):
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


def _spin_until(clients, predicate, timeout, what):
    """Spin the clients' shared executor and drain their recorders until ``predicate()``."""
    deadline = time.monotonic() + timeout
    while True:
        for client in clients:
            client.poll_recorder()
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise GraphError(f'timed out after {timeout:g} s waiting for {what} (namespaces '
                             f'{[client.namespace for client in clients]})')
        clients[0].executor.spin_once(timeout_sec=_POLL_S)


class _EpisodeRun:
    """One running episode of a GraphClient: its announcement, recorder and abort monitor."""

    def __init__(self, client, ready, duration, limits, fallback_gains, recorder):
        self.client = client
        self.recorder = recorder
        self.limits = limits
        self.fallback_gains = fallback_gains
        self.episode = ready.get('episode', -1)
        self.control_period = float(ready.get('control_period') or 0.0) or \
            1.0 / client.get_parameters(CONTROLLER, ['control_rate'])['control_rate']
        self.period_ns = seconds_to_ns(self.control_period)
        self.duration = float(duration if duration is not None else ready['duration'])
        self.steps_total = round(self.duration / self.control_period)
        self.start_ns = ready.get('start_time_ns')
        self.mode = ready.get('mode') or client.mode
        self.abort_reason = ''
        self.abort_status = ''
        self.end_status = None
        self.ended_at = None

    def poll(self):
        """Check new samples against the limits; return True once the episode has ended."""
        if self.end_status is None:
            self._check_limits()
        client = self.client
        if self.end_status is None and client.with_plant:
            status = client._latest_status(self.episode, ('completed', 'aborted'))
            if status is not None:
                self.end_status = status
                if self.start_ns is None:
                    self.start_ns = status.get('start_time_ns')
            elif self.start_ns is None:
                started = client._latest_status(self.episode, ('started',))
                self.start_ns = None if started is None else started.get('start_time_ns')
        elif self.end_status is None and self.start_ns is not None:
            now = client.node.get_clock().now().nanoseconds
            if now >= self.start_ns + self.steps_total * self.period_ns + self.period_ns:
                self.end_status = {'status': 'completed', 'reason': ''}
        if self.end_status is None:
            return False
        # Every sample the result needs must have arrived before it is built; result() reports
        # what is still missing after the grace period.
        if self.abort_status or self.end_status.get('status') != 'completed':
            return True
        if self.mode == 'sim':
            # A lockstep faster than this client completes before every sample was checked;
            # the record must still end where the batch episode would have stopped.
            self._check_limits()
            if self.abort_status:
                return True
        if self.ended_at is None:
            self.ended_at = time.monotonic()
        if time.monotonic() - self.ended_at > RECORDING_GRACE_S:
            return True
        return self._sim_complete() if self.mode == 'sim' else self._realtime_covered()

    def _realtime_covered(self):
        last = self.start_ns + (self.steps_total - 1) * self.period_ns
        recorder = self.recorder
        return (recorder.state and max(recorder.state) >= last and recorder.reference
                and recorder.latest_reference[0] >= last)

    def _sim_complete(self):
        steps = self.end_status.get('steps', self.steps_total)
        window = range(self.start_ns, self.start_ns + steps * self.period_ns, self.period_ns)
        tables = [self.recorder.state, self.recorder.reference]
        if self.client.record_command_and_load:
            tables += [self.recorder.command, self.recorder.load]
        return all(s in table for table in tables for s in window)

    def _check_limits(self):
        if self.start_ns is None:
            return
        recorder = self.recorder
        done = 0
        for stamp in recorder.unchecked:
            if stamp < self.start_ns:
                done += 1
                continue
            reference = self._reference_at(stamp)
            if reference is None:
                break
            done += 1
            reason = self.limits.violation(reference, recorder.state[stamp][0])
            if reason:
                self._abort(reason)
                break
        del recorder.unchecked[:done]

    def _reference_at(self, stamp):
        if self.mode == 'sim':
            sample = self.recorder.reference.get(stamp)
            return None if sample is None else sample[0]
        # Real time: the newest reference, the one the controller also acts on.
        latest = self.recorder.latest_reference
        return None if latest is None else latest[1]

    def _abort(self, reason):
        client = self.client
        self.abort_status, self.abort_reason = reason.split(':', 1)[0], reason
        if self.fallback_gains is not None:
            client.set_gains(*self.fallback_gains)
        # Hold the reference at the scenario start, and stop the plant's episode if it has one.
        client._trigger(f'{LOAD_PROFILE}/reset')
        if client.with_plant:
            client._trigger(f'{PLANT}/reset')
        self.end_status = {'status': self.abort_status, 'reason': reason}
        client.node.get_logger().warning(
            f'episode {self.episode} in namespace {client.namespace!r} aborted: {reason}')

    def result(self):
        """Build the GraphEpisode from the recorded samples."""
        self.client._recorder = None
        n = self.steps_total
        period = self.control_period
        time_grid = np.arange(n) * period
        status = self.abort_status or self.end_status.get('status', 'aborted')
        reason = self.abort_reason or self.end_status.get('reason', '')
        columns = self._sim_columns(n) if self.mode == 'sim' else self._realtime_columns(n)
        steps = int(np.count_nonzero(np.isfinite(columns['position'])))
        if status == 'completed' and self.mode == 'sim' and self.recorder.conflicts:
            raise GraphError(f'episode {self.episode}: {self.recorder.conflicts} samples arrived '
                             f'twice with the same stamp and different values; the lockstep is '
                             f'broken')
        itae = math.inf
        if status == 'completed':
            # Sim mode: every signal of every step exists; real time: the ITAE's two.
            needed = ('position', 'reference', 'command', 'load') if (
                self.mode == 'sim' and self.client.record_command_and_load) \
                else ('position', 'reference')
            missing = {name: int(np.count_nonzero(np.isnan(columns[name]))) for name in needed}
            missing = {name: count for name, count in missing.items() if count}
            if missing:
                raise RecordingIncomplete(
                    f'episode {self.episode} in namespace {self.client.namespace!r}: samples '
                    f'{missing} of {n} control periods never reached this client (a reliable '
                    f'writer drops what its history depth cannot hold while a reader lags); '
                    f'the episode record would be wrong')
            itae = itae_on_grid(np.ascontiguousarray(columns['reference'], dtype=float),
                                np.ascontiguousarray(columns['position'], dtype=float), period)
        return GraphEpisode(namespace=self.client.namespace, episode=self.episode,
                            status=status, reason=reason, mode=self.mode,
                            control_period=period, time=time_grid, steps=steps, itae=itae,
                            **columns)

    def _sim_columns(self, n):
        recorder = self.recorder
        columns = {name: np.full(n, np.nan) for name in
                   ('reference', 'reference_rate', 'position', 'velocity', 'hydraulic_force',
                    'command', 'load')}
        for table, names in ((recorder.state, ('position', 'velocity', 'hydraulic_force')),
                             (recorder.reference, ('reference', 'reference_rate')),
                             (recorder.command, ('command',)), (recorder.load, ('load',))):
            for stamp, value in table.items():
                offset = stamp - self.start_ns
                k, rest = divmod(offset, self.period_ns)
                if rest or not 0 <= k < n:
                    continue
                values = value if isinstance(value, tuple) else (value,)
                for name, v in zip(names, values):
                    columns[name][k] = v
        # Reference and feedback of a step must both exist; a gap would bias the ITAE.
        gaps = np.isnan(columns['reference']) & np.isfinite(columns['position'])
        columns['position'][gaps] = np.nan
        return columns

    def _realtime_columns(self, n):
        recorder = self.recorder
        grid = self.start_ns + np.arange(n) * self.period_ns
        columns = {}
        for table, names in ((recorder.state, ('position', 'velocity', 'hydraulic_force')),
                             (recorder.reference, ('reference', 'reference_rate')),
                             (recorder.command, ('command',)), (recorder.load, ('load',))):
            stamps = np.array(sorted(table), dtype=np.int64)
            values = np.array([table[s] if isinstance(table[s], tuple) else (table[s],)
                               for s in stamps], float).reshape(len(stamps), len(names))
            for i, name in enumerate(names):
                column = np.full(n, np.nan)
                if stamps.size:
                    inside = (grid >= stamps[0]) & (grid <= stamps[-1])
                    column[inside] = np.interp(grid[inside], stamps, values[:, i])
                columns[name] = column
        gaps = np.isnan(columns['reference']) & np.isfinite(columns['position'])
        columns['position'][gaps] = np.nan
        return columns


def run_episodes(clients, duration=None, timeout=None, limits=None):
    """Run one episode on each graph copy at the same time.

    Parameters
    ----------
    clients : sequence of GraphClient
        One per namespace; they must share one node (one executor spins them all).
    duration, timeout, limits
        As for :meth:`GraphClient.run_episode`.

    Returns
    -------
    list of GraphEpisode
        In the order of ``clients``.
    """
    clients = list(clients)
    if len({id(c.executor) for c in clients}) > 1:
        raise GraphError('clients must share one node/executor to run episodes concurrently')
    results = [None] * len(clients)
    pending = list(range(len(clients)))
    for attempt in range(RECORD_RETRIES + 1):
        runs = [clients[i].start_episode(duration, limits) for i in pending]
        deadline_s = max(run.client._episode_timeout(run, timeout) for run in runs)
        # Every run is polled each round (no short-circuit): each one checks its own limits.
        _spin_until(clients, lambda: all([run.poll() for run in runs]), deadline_s,
                    f'episodes {[run.episode for run in runs]} to end')
        retry = []
        for i, run in zip(pending, runs):
            try:
                results[i] = run.result()
            except RecordingIncomplete as exc:
                if run.mode != 'sim' or attempt == RECORD_RETRIES:
                    raise
                run.client.node.get_logger().warning(f'{exc}; re-running the episode')
                retry.append(i)
        if not retry:
            break
        pending = retry
    return results


class GainRollback:
    """Evaluate gains on a live graph, putting the last good gains back after an abort.

    The tuner's real-time evaluator: a particle whose episode breaks a limit (tracking error or
    stroke) is aborted at once and the controller gets the last gains that completed an episode,
    so a real actuator is never left running on gains known to be bad.

    Parameters
    ----------
    client : GraphClient
        The graph copy to use.
    last_good : tuple of float, optional
        Known-good (KI, KP, KU); default: the controller's current gains.
    """

    def __init__(self, client, last_good=None):
        self.client = client
        self.last_good = tuple(client.get_gains() if last_good is None else last_good)

    def evaluate(self, gains, duration=None, timeout=None, limits=None):
        """Run one episode with ``gains`` = (KI, KP, KU); return its :class:`GraphEpisode`.

        A completed episode makes ``gains`` the new last good set; an aborted one (by a limit
        or by the plant) or a failed one leaves the controller on the last good set. Refused
        gains raise :class:`ParameterRefused` and change nothing.
        """
        try:
            episode = self.client.run_episode(duration, timeout, limits, self.last_good, gains)
        except GraphError:
            self.client.set_gains(*self.last_good)
            raise
        if episode.ok:
            self.last_good = tuple(float(g) for g in gains)
        else:
            self.client.set_gains(*self.last_good)
        return episode

