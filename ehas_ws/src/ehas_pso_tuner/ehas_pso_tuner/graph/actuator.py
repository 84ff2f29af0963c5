"""What stands in the actuator's place of a graph copy, as the graph client sees it.

:class:`PlantActuator`: the plant node. It runs the episodes: ``plant/reset`` announces
``ready`` on ``episode/status``, ``plant/start_episode`` starts it, the plant announces
``completed`` or ``aborted``; its parameters (leakage opening, initial position) can be set.

:class:`DriverActuator`: a real actuator driver (docs/driver.md, realtime mode only). There is
no episode status and nothing can teleport the cylinder back: after a reset the client waits
until the actuator has settled at the scenario's start, and an episode is a window of wall time
started with ``load_profile/start_episode``.

A :class:`~ehas_pso_tuner.graph.client.GraphClient` holds one of the two, chosen once from its
``with_plant`` argument; the client, :class:`~ehas_pso_tuner.graph.episode_run.EpisodeRun` and
the live-graph evaluator ask it instead of branching.
"""
import collections
import time

from std_msgs.msg import String
from std_srvs.srv import Trigger

from ehas_graph import contract
from ehas_graph.contract import CONTROLLER, LOAD_PROFILE, PLANT, qos
from ehas_graph.stamps import seconds_to_ns
from ehas_pso_tuner.errors import GraphError, TunerError
from ehas_pso_tuner.graph.limits import EpisodeLimits

#: Without a plant: seconds the actuator must stay within settle_tolerance before a start.
SETTLE_HOLD_S = 0.2
#: Wall seconds given to the transient-local episode/status history after discovery.
STATUS_SETTLE_S = 0.3
#: Topic endpoints (topic, kind) only a graph with the plant node has.
_PLANT_ENDPOINTS = ((contract.VALVE_COMMAND_TOPIC, 'subscription'),
                    (contract.LOAD_TOPIC, 'publisher'),
                    (contract.LOAD_TOPIC, 'subscription'),
                    (contract.STATUS_TOPIC, 'publisher'))


class PlantActuator:
    """The plant node in the actuator's place: it announces and runs the episodes.

    Parameters
    ----------
    client : GraphClient
        The client of the graph copy (its node gets the ``episode/status`` subscription).
    """

    #: Services of the actuator's side an episode needs (relative names).
    services = (f'{PLANT}/reset', f'{PLANT}/start_episode')
    endpoints = _PLANT_ENDPOINTS

    def __init__(self, client):
        self.client = client
        # Only the last few matter: a reset waits for the newest 'ready'.
        self._statuses = collections.deque(maxlen=100)
        self._status_sub = client.node.create_subscription(
            String, client.full_name(contract.STATUS_TOPIC), self._on_status, qos('status'))

    def close(self):
        """Destroy the status subscription."""
        self.client.node.destroy_subscription(self._status_sub)

    def _on_status(self, msg):
        try:
            status = contract.decode_status(msg.data)
        except ValueError:
            self.client.node.get_logger().error(
                f'{self.client.full_name(contract.STATUS_TOPIC)}: not JSON: {msg.data!r}')
            return
        self._statuses.append(status)

    def latest_status(self, episode=None, states=None):
        """The newest episode/status of ``episode`` (any: None) in ``states``, or None."""
        for status in reversed(self._statuses):
            if episode is not None and status.get('episode') != episode:
                continue
            if states is None or status.get('status') in states:
                return status
        return None

    def after_discovery(self):
        """Wait for the transient-local history of episode/status (shortly after matching):
        :meth:`reset` must know the plant's last episode number to recognise the new 'ready'."""
        settle = time.monotonic() + STATUS_SETTLE_S
        self.client.spin_until(lambda: time.monotonic() > settle, STATUS_SETTLE_S + 1.0,
                               'the episode/status history')

    def reset(self):
        """Reset the plant (after the controller and the load profile); return its ``ready``."""
        previous = self.latest_status()
        after = -1 if previous is None else previous.get('episode', -1)
        self.client.trigger(f'{PLANT}/reset')
        return self.client.spin_until(
            lambda: next((s for s in reversed(self._statuses) if s.get('status') == 'ready'
                          and s.get('episode', -1) > after), None),
            self.client.timeout, f'{self.client.full_name(PLANT)} to announce ready')

    def episode_duration(self, duration):
        """Set the plant's ``episode_duration`` to ``duration`` (s) if given; return it."""
        if duration is not None:
            self.client.set_parameters(PLANT, episode_duration=duration)
        return duration

    def before_reset(self, gains):
        """Put ``gains`` (KI, KP, KU) on the controller before the reset, if given."""
        if gains is not None:
            self.client.set_gains(*gains)

    def after_reset(self, recorder, reset_ns, gains):
        """Nothing to wait for: the reset put the plant at the start."""

    def start(self, run):
        """Start the plant's episode; the plant refuses while it does not yet see its lockstep
        peers (discovery of freshly started nodes), which is retried until the timeout."""
        client = self.client
        service = client.full_name(f'{PLANT}/start_episode')
        deadline = time.monotonic() + client.timeout
        while True:
            response = client.call(Trigger, f'{PLANT}/start_episode', Trigger.Request())
            if response.success:
                return
            if 'not connected' not in response.message or time.monotonic() > deadline:
                raise GraphError(f'{service} failed: {response.message}')
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                client.executor.spin_once(timeout_sec=0.02)

    def poll_end(self, run):
        """Set ``run.end_status`` (and ``run.start_ns``) from the plant's announcements."""
        status = self.latest_status(run.episode, ('completed', 'aborted'))
        if status is not None:
            run.end_status = status
            if run.start_ns is None:
                run.start_ns = status.get('start_time_ns')
        elif run.start_ns is None:
            started = self.latest_status(run.episode, ('started',))
            run.start_ns = None if started is None else started.get('start_time_ns')

    def episode_log(self, run):
        """The messages of ``run`` from its reset on (the plant's ready announcement on)."""
        return run.recorder.log

    def applied_latency(self, run):
        """The plant's latencies of the commands it applied in ``run`` (its ``latency`` status
        field at the end: ``{'sample_to_apply': ..., 'arrival_to_apply': ...}``), or None."""
        status = self.latest_status(run.episode, ('completed', 'aborted'))
        return None if status is None else status.get('latency')

    def stop(self):
        """Stop the plant's running episode (a client-side abort)."""
        self.client.trigger(f'{PLANT}/reset')

    def check_fixed(self, control_period, n_substeps):
        """Raise TunerError unless the plant's read-only ``control_period`` (s) and
        ``n_substeps`` are these."""
        client = self.client
        fixed = client.get_parameters(PLANT, ['control_period', 'n_substeps'])
        if fixed['control_period'] != control_period:
            raise TunerError(f'control_period={control_period!r} is not allowed: the plant in '
                             f'namespace {client.namespace!r} runs control_period='
                             f'{fixed["control_period"]!r} s (read-only; use that value or '
                             'restart the graph)')
        if fixed['n_substeps'] != n_substeps:
            raise TunerError(f'n_substeps={n_substeps!r} is not allowed: the plant in '
                             f'namespace {client.namespace!r} runs n_substeps='
                             f'{fixed["n_substeps"]!r} (read-only; use that value or restart '
                             'the graph)')

    def fixed_leakage_opening(self, leakage_openings):
        """None: the plant's leakage opening is set per episode."""
        return None

    def set_initial_position(self, position):
        """Set the plant's reset position (m)."""
        self.client.set_plant_parameters(initial_position=position)

    def limits(self, error_limit):
        """The ROS-free episode's limits: position within [0, stroke], |error| <= error_limit."""
        stroke = self.client.get_parameters(PLANT, ['stroke'])['stroke']
        return EpisodeLimits(error_limit=error_limit, min_position=0.0,
                             max_position=float(stroke))


class DriverActuator:
    """A real actuator driver in the plant's place (realtime mode only, docs/driver.md).

    Parameters
    ----------
    client : GraphClient
    settle_tolerance : float
        Distance to the scenario's start position (m) the actuator must reach before an
        episode starts.
    """

    services = (f'{LOAD_PROFILE}/start_episode',)
    endpoints = ()

    def __init__(self, client, settle_tolerance):
        self.client = client
        self.settle_tolerance = settle_tolerance

    def close(self):
        """Nothing to destroy."""

    def after_discovery(self):
        """No episode/status to wait for."""

    def reset(self):
        """No plant to reset: ``{}`` (no ``ready`` status)."""
        return {}

    def episode_duration(self, duration):
        """``duration`` (s), or without one the scenario's duration."""
        return float(self.client.scenario().duration) if duration is None else duration

    def before_reset(self, gains):
        """Refuse unless the graph runs in realtime mode; the gains wait for the settling."""
        mode = self.client.mode
        if mode != 'realtime':
            raise GraphError(f'with_plant=False is not allowed in {mode!r} mode: a driver '
                             f'graph runs in realtime mode (docs/driver.md)')

    def after_reset(self, recorder, reset_ns, gains):
        """Wait until the actuator has stayed within ``settle_tolerance`` of the held start
        reference for ``SETTLE_HOLD_S`` (under the gains already on the controller), then reset
        the controller and apply ``gains``."""
        client = self.client
        hold_ns = seconds_to_ns(SETTLE_HOLD_S)

        def settled():
            latest = recorder.latest_reference
            fresh = sorted(s for s in recorder.state if s >= reset_ns)
            if not fresh or latest is None or latest[0] < reset_ns or \
                    fresh[-1] - fresh[0] < hold_ns:
                return False
            # In tolerance for the whole hold window: there, not just passing through.
            window = [s for s in fresh if s >= fresh[-1] - hold_ns]
            return all(abs(latest[1] - recorder.state[s][0]) <= self.settle_tolerance
                       for s in window)
        client.spin_until(settled, client.timeout,
                          f'the actuator to settle within {self.settle_tolerance} m of the '
                          f'scenario start')
        # The episode starts from a fresh law (u_{-1} = 0), as after a plant reset.
        client.trigger(f'{CONTROLLER}/reset')
        if gains is not None:
            client.set_gains(*gains)

    def start(self, run):
        """Start the scenario now; the episode's window begins at this stamp."""
        self.client.trigger(f'{LOAD_PROFILE}/start_episode')
        run.start_ns = self.client.node.get_clock().now().nanoseconds

    def poll_end(self, run):
        """Set ``run.end_status`` once the window of ``run.steps_total`` periods has passed."""
        if run.start_ns is None:
            return
        now = self.client.node.get_clock().now().nanoseconds
        if now >= run.start_ns + run.steps_total * run.period_ns + run.period_ns:
            run.end_status = {'status': 'completed', 'reason': ''}

    def episode_log(self, run):
        """The messages of ``run`` from its start on (not the settling after the reset)."""
        return run.recorder.log.since(run.start_ns)

    def applied_latency(self, run):
        """The driver's latencies of the commands it applied, from its newest ``/diagnostics``
        status (since its start-up: a driver has no episodes), or None if it reports none."""
        return self.client.loop_reports.driver_latency()

    def stop(self):
        """Nothing beyond the load profile's reset: the driver has no episode."""

    def check_fixed(self, control_period, n_substeps):
        """No plant parameters to check."""

    def fixed_leakage_opening(self, leakage_openings):
        """The one physical leakage opening (m) of a real actuator.

        Raises
        ------
        TunerError
            If more than one is given.
        """
        if len(leakage_openings) > 1:
            raise TunerError(f'leakage_openings={list(leakage_openings)!r} is not allowed '
                             'without a plant node: a real actuator has one leakage opening; '
                             'give one value')
        return leakage_openings[0]

    def set_initial_position(self, position):
        """Nothing: a real cylinder is brought to the start by the controller (settling)."""

    def limits(self, error_limit):
        """A real cylinder: the controller's stroke limits are the safe range."""
        stroke = self.client.get_parameters(CONTROLLER, ['min_position', 'max_position'])
        return EpisodeLimits(error_limit=error_limit,
                             min_position=float(stroke['min_position']),
                             max_position=float(stroke['max_position']))
