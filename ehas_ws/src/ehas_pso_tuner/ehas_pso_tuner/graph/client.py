"""Client of the live node graph: set gains and plant parameters, reset, run and record episodes.

Follows the client sequence of docs/interfaces.md: subscribe to ``episode/status``
(transient-local), set parameters through the standard services
(:class:`~ehas_pso_tuner.graph.parameters.NodeParameters`), reset the controller, the load
profile and the plant (last), wait for ``ready``, start the episode and wait for ``completed``
or ``aborted`` (:mod:`~ehas_pso_tuner.graph.episode_run`). One :class:`GraphClient` drives one
graph copy (one namespace); several clients may share one rclpy node and run their episodes at
the same time with :func:`~ehas_pso_tuner.graph.episode_run.run_episodes`.

The recorded feedback is turned into the fitness exactly as ``ehas_pso_tuner.episode`` does:
``ITAE = sum_k t_k |r_k - y_k| T`` on the control grid ``t_k = k T``, the feedback ``y_k`` and the
reference ``r_k`` matched by their stamps (sim mode: exact integer nanoseconds). In real-time mode
the recorded samples are resampled onto the same grid (linear interpolation in their stamps).

The client spins its node's executor; a node without one gets rclpy's events executor
(:func:`ehas_graph.runtime.make_executor`). The recording subscriptions live on a node of their
own (:class:`~ehas_pso_tuner.graph.recording.EpisodeRecorder`, not seen as a peer by
:meth:`GraphClient.wait_for_graph`) whose messages are taken directly between short waits of the
executor, a few microseconds each: the recorder keeps up with a lockstep several times faster
than real time and this process stays off its critical path. Each episode keeps its messages as
received (:attr:`GraphEpisode.log <ehas_pso_tuner.graph.episode_run.GraphEpisode>`), the live log
of exactly the episode whose samples gave the ITAE.
"""
import dataclasses
import time

from rclpy.clock import Clock, ClockType
from std_srvs.srv import SetBool, Trigger

from ehas_fuzzy_controller.errors import FuzzyControllerError
from ehas_fuzzy_controller.fis_io import rules_from_json
from ehas_fuzzy_controller.safety import ControllerSettings
from ehas_graph import contract
from ehas_graph.contract import CONTROLLER, LOAD_PROFILE, PLANT
from ehas_graph.runtime import make_executor
from ehas_load_profile.scenario import ExcavatorScenario, build_scenario
from ehas_plant.parameters import PlantParameters
from ehas_pso_tuner.episode import run_episode
from ehas_pso_tuner.errors import GraphError, check_real
from ehas_pso_tuner.graph.actuator import DriverActuator, PlantActuator
from ehas_pso_tuner.graph.episode_run import RECORD_RETRIES, EpisodeRun, spin_until
from ehas_pso_tuner.graph.limits import EpisodeLimits
from ehas_pso_tuner.graph.loop_report import LoopReports
from ehas_pso_tuner.graph.parameters import NodeParameters, answer
from ehas_pso_tuner.graph.recording import EpisodeRecorder, RecordingIncomplete
from ehas_pso_tuner.outputs import GAIN_NAMES


#: Longest time between two drains of the recorder while the executor spins (s): 10 samples
#: per stream of a 1 kHz graph.
DRAIN_PERIOD_S = 0.01


@dataclasses.dataclass(frozen=True)
class GraphSettings:
    """The settings a graph copy runs with, as the ROS-free cores' objects.

    Attributes
    ----------
    plant_params : ehas_plant.parameters.PlantParameters
        Every PlantParameters field, read from the plant node.
    controller : ehas_fuzzy_controller.safety.ControllerSettings
        Gains, output limit, control rate, rule table and limits, read from the controller; the
        table of a ``rules_file`` is the one the controller answers on its ``rules`` service
        (:meth:`GraphClient.running_rules`), never the path read again in this process.
    scenario : ExcavatorScenario, IdentificationScenario or FileScenario
        Of ``ehas_load_profile.scenario``, built from the load profile's parameters as the node
        builds it.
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


@dataclasses.dataclass(frozen=True)
class RunningRules:
    """The rule table a controller runs, as its ``rules`` service answers.

    Attributes
    ----------
    rules : numpy.ndarray of int64, shape (7, 7)
    sha256 : str
        ``ehas_fuzzy_controller.fis.rules_sha256(rules)``.
    rule_base : str
        The controller's phrase for it (``ControllerSettings.rule_base``).
    """

    rules: object
    sha256: str
    rule_base: str


#: Refusals of ``fuzzy_controller/arm`` that end once samples arrive (the controller's
#: ``RealtimeLoop.arm`` messages); any other refusal (a bad sample or reference) is final.
ARM_WAITING_FOR = ('no feedback on', 'no fresh feedback', 'no reference on')


def arm_may_succeed_later(message):
    """True if an arming refusal ``message`` only waits for feedback or a reference."""
    return any(reason in message for reason in ARM_WAITING_FOR)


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
        with ``load_profile/start_episode`` (real-time mode only). Chooses :attr:`actuator`
        (:class:`~ehas_pso_tuner.graph.actuator.PlantActuator` or
        :class:`~ehas_pso_tuner.graph.actuator.DriverActuator`).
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
        settle_tolerance = check_real('settle_tolerance', settle_tolerance, 0.0,
                                      min_inclusive=False, unit='m')
        executor = node.executor
        if executor is None:
            executor = make_executor(context=node.context)
            executor.add_node(node)
        # Held strongly: a node refers to its executor only weakly.
        self.executor = executor
        self._params = {name: NodeParameters(node, self.full_name(name), self.timeout, executor)
                        for name in (PLANT, CONTROLLER, LOAD_PROFILE)}
        self._service_clients = {}
        #: The plant node or a driver in the actuator's place (graph.actuator).
        self.actuator = (PlantActuator(self) if with_plant
                         else DriverActuator(self, settle_tolerance))
        self.record_command_and_load = bool(record_command_and_load)
        # Taken raw and decoded with the nodes' own CDR layouts (about 1 us per sample against
        # about 10 us through rclpy's message conversion), so that this recorder keeps up with
        # a lockstep graph several times faster than real time.
        self._recorder = EpisodeRecorder(node.context, self.namespace,
                                         self.record_command_and_load)
        # A realtime graph publishes at 1 kHz between episodes too. Left untaken while this
        # client sets parameters, the recorder's reliable 5000-deep readers filled up, and this
        # process's Fast DDS event thread then spent its time in linear history searches for
        # each sample to acknowledge, holding the reader's lock against the receive thread
        # that also brings the nodes' answers: from the second realtime episode on, answers
        # stopped arriving for 30 s (docs/performance-log.md, 2026-12-22). Whenever the
        # executor spins, the recorder is drained (dropped outside a recording).
        self._drain = node.create_timer(DRAIN_PERIOD_S, self._recorder.poll,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        #: The nodes' /diagnostics: the controller's disarms and the loops' latencies.
        self.loop_reports = LoopReports(self)
        self._mode = None

    def full_name(self, name):
        """Absolute name of the graph name ``name`` (relative) in this client's namespace."""
        return f'/{self.namespace}/{name}' if self.namespace else f'/{name}'

    def close(self):
        """Destroy what this client created (the shared ``node`` stays the caller's)."""
        for client in self._service_clients.values():
            self.node.destroy_client(client)
        self._service_clients.clear()
        self.node.destroy_timer(self._drain)
        self.actuator.close()
        self.loop_reports.close()
        self._recorder.close()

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
        return self._param_client(node_name).get(names)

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
        self._param_client(node_name).set_atomically(values)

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
        controller_names = ControllerSettings.parameter_names()
        plant = self.get_parameters(PLANT, plant_names + ['n_substeps', 'initial_position'])
        controller = self.get_parameters(CONTROLLER, controller_names)
        if controller['rules_file']:
            # The path is the controller's (its host, its working directory, the file as it
            # was at its start): the table comes from the controller.
            controller['file_rules'] = tuple(map(tuple, self.running_rules().rules.tolist()))
        scenario = self.scenario()
        try:
            return GraphSettings(
                plant_params=PlantParameters(**{name: plant[name] for name in plant_names}),
                controller=ControllerSettings(**controller), scenario=scenario,
                n_substeps=plant['n_substeps'], initial_position=plant['initial_position'])
        except (ValueError, TypeError) as exc:
            raise GraphError(f'the graph in namespace {self.namespace!r} runs settings the '
                             f'cores refuse: {exc}') from None

    def running_rules(self):
        """The rule table the controller runs now (its ``rules`` service).

        Returns
        -------
        RunningRules

        Raises
        ------
        GraphError
            If the controller does not answer or its answer is not a valid table with its hash.
        """
        service = f'{CONTROLLER}/rules'
        text = self.trigger(service, idempotent=True)
        try:
            return RunningRules(*rules_from_json(text, self.full_name(service)))
        except FuzzyControllerError as error:
            raise GraphError(str(error)) from None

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
            return build_scenario(profile['scenario'], fields)
        except (ValueError, TypeError) as exc:
            raise GraphError(f'the load profile in namespace {self.namespace!r} runs a scenario '
                             f'the core refuses: {exc}') from None

    def _param_client(self, node_name):
        if node_name not in self._params:
            raise GraphError(f'node_name={node_name!r} is not allowed: use one of '
                             f'{sorted(self._params)}')
        return self._params[node_name]

    # --- services and status ----------------------------------------------------------------

    def call(self, srv_type, service, request, idempotent=False):
        """Call ``service`` (relative) with ``request``; return the response or raise.

        ``idempotent``: the request may be sent again while no answer came. Fast DDS drops a
        response when the server has not yet matched this client's response reader, which
        happens to a client created shortly before its first call (rmw_fastrtps issue 842), so
        a request that may be repeated is (:func:`~ehas_pso_tuner.graph.parameters.answer`);
        one that may not (start_episode, the plant's reset with its episode number) is sent
        once.
        """
        full = self.full_name(service)
        client = self._service_clients.get(full)
        if client is None:
            client = self._service_clients[full] = self.node.create_client(srv_type, full)
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise GraphError(f'service {full} is not available after {self.timeout:g} s: is the '
                             f'graph running in namespace {self.namespace!r} on this '
                             f'ROS_DOMAIN_ID?')
        if idempotent:
            response = answer(self.executor, lambda: client.call_async(request), self.timeout)
            if response is None:
                raise GraphError(f'service {full} did not answer within {self.timeout:g} s')
            return response
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=self.timeout)
        if not future.done():
            client.remove_pending_request(future)
            raise GraphError(f'service {full} did not answer within {self.timeout:g} s')
        return future.result()

    def trigger(self, service, idempotent=False):
        """Call the Trigger service ``service`` (relative); return its message or raise
        (``idempotent``: see :meth:`call`)."""
        response = self.call(Trigger, service, Trigger.Request(), idempotent)
        if not response.success:
            raise GraphError(f'{self.full_name(service)} failed: {response.message}')
        return response.message

    def arm(self):
        """Arm the controller (``fuzzy_controller/arm``); return its message.

        Realtime mode: bumpless from the measured position (docs/driver.md, "Arming"); a
        refusal for missing or stale feedback or a missing reference (a node just started or
        reset, a loaded machine) is asked again until ``timeout``.

        Raises
        ------
        GraphError
            If the controller still refuses after ``timeout`` (the message says why).
        """
        deadline = time.monotonic() + self.timeout
        while True:
            # Arming again re-arms from the newest sample: a repeated request is harmless.
            response = self.call(SetBool, f'{CONTROLLER}/arm', SetBool.Request(data=True),
                                 idempotent=True)
            if response.success:
                return response.message
            if not arm_may_succeed_later(response.message) or time.monotonic() > deadline:
                raise GraphError(f'{self.full_name(CONTROLLER)}/arm refused: '
                                 f'{response.message}')
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout, what):
        """Spin and drain the recorder until ``predicate()`` is true; return its value."""
        return spin_until([self], predicate, timeout, what)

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
        names = [f'{CONTROLLER}/reset', f'{LOAD_PROFILE}/reset', *self.actuator.services]
        clients = []
        for name in names:
            full = self.full_name(name)
            if full not in self._service_clients:
                self._service_clients[full] = self.node.create_client(Trigger, full)
            clients.append(self._service_clients[full])
        deadline = time.monotonic() + timeout
        try:
            self.spin_until(lambda: all(c.service_is_ready() for c in clients), timeout,
                             'the graph services')
        except GraphError:
            missing = [c.srv_name for c in clients if not c.service_is_ready()]
            raise GraphError(f'services {missing} are not available after {timeout:g} s: start '
                             f'the graph in namespace {self.namespace!r} on this ROS_DOMAIN_ID '
                             f'(scripts/run_sim.sh)') from None
        endpoints = [(contract.STATE_TOPIC, 'publisher'), (contract.STATE_TOPIC, 'subscription'),
                     (contract.VALVE_COMMAND_TOPIC, 'publisher'),
                     (contract.REFERENCE_TOPIC, 'publisher'),
                     (contract.REFERENCE_TOPIC, 'subscription'), *self.actuator.endpoints]
        # Samples a reliable volatile writer sends before its reader is matched are lost, so
        # every lockstep endpoint must be in the graph before the first episode.
        self.spin_until(lambda: not self._missing_endpoints(endpoints),
                         max(deadline - time.monotonic(), 0.1),
                         f'the graph endpoints {self._missing_endpoints(endpoints)}')
        self.actuator.after_discovery()
        if self.mode == 'realtime':
            # A real-time loop runs all the time: wait until the controller answers feedback,
            # so that an episode does not start while nodes are still discovering each other.
            recorder = self._recorder.start()

            def flowing():
                answered = (set(recorder.command) & set(recorder.state)
                            if self.record_command_and_load else recorder.state)
                return bool(answered) and bool(recorder.reference)
            try:
                self.spin_until(flowing,
                                 max(deadline - time.monotonic(), 0.1),
                                 'the controller to answer feedback')
            finally:
                self._recorder.stop()

    def _missing_endpoints(self, endpoints):
        own = self._recorder.node.get_name()
        missing = []
        for topic, kind in endpoints:
            get = (self.node.get_publishers_info_by_topic if kind == 'publisher'
                   else self.node.get_subscriptions_info_by_topic)
            if not any(info.node_name != own for info in get(self.full_name(topic))):
                missing.append(f'{kind} of {self.full_name(topic)}')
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
        # Sent again without an answer: either reset done twice in a row is done once, and the
        # first call of a new client lost its answer under load (rmw_fastrtps 842; see call).
        self.trigger(f'{CONTROLLER}/reset', idempotent=True)
        self.trigger(f'{LOAD_PROFILE}/reset', idempotent=True)
        return self.actuator.reset()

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
        actuator = self.actuator
        duration = actuator.episode_duration(duration)
        actuator.before_reset(gains)
        # Record from before the reset: the load profile publishes its first samples the moment
        # the plant announces ready. Older leftovers fall outside the episode's stamp window.
        recorder = self._recorder.start()
        reset_ns = self.node.get_clock().now().nanoseconds
        ready = self.reset()
        if self.mode == 'realtime':
            # Realtime controllers start disarmed and stay so after a fault (docs/driver.md);
            # in sim mode the reset armed it.
            self.arm()
        actuator.after_reset(recorder, reset_ns, gains)
        run = EpisodeRun(self, ready, duration, limits, fallback_gains, recorder)
        actuator.start(run)
        return run

    def finish_episode(self, run, timeout=None):
        """Wait for the episode of ``run`` to end and return its :class:`GraphEpisode`."""
        timeout = self.episode_timeout(run, timeout)
        self.spin_until(run.poll, timeout, f'episode {run.episode} to end')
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

    def episode_timeout(self, run, timeout):
        """Wall seconds to wait for ``run``: ``timeout``, or 30 s plus ten times its length."""
        if timeout is None:
            return 30.0 + 10.0 * run.duration
        return check_real('timeout', timeout, 0.0, min_inclusive=False, unit='s')

    # --- recording --------------------------------------------------------------------------

    def stop_recording(self):
        """Drop messages from now on (an episode's record is complete); its log gets the
        offered QoS of every topic's publishers."""
        self._recorder.stop()

    def poll_recorder(self):
        """Take every message that has arrived into the open recording (no wait)."""
        self._recorder.poll()
